"""config.yaml of a Heritage-Recon scene, as NeuralRecon-W's README writes it (a flow mapping with
comments), and its bad forms."""

import numpy as np
import pytest

from cpast_studio.evaluation.scene_config import read_scene_config
from cpast_studio.utils.errors import CpastUserError

THEIR_EXAMPLE = """{
    name: brandenburg_gate, # scene name
    origin: [ 0.568699, -0.0935532, 6.28958 ],
    radius: 4.6,
    eval_bbx: [[-14.95992661, -1.97035599, -16.59869957],[48.60944366, 30.66258621, 12.81980324]],
    voxel_size: 0.25,
    min_track_length: 10,
    # The following configuration is only used in evaluation, can be ignored for your own scene
    sfm2gt: [[0, -2, 0, 389000.5],
            [ 2, 0, 0, 5819000.25],
            [ 0, 0, 2, 34],
            [ 0, 0, 0, 1]],
}
"""


def test_reads_neuralrecon_ws_flow_style_config(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text(THEIR_EXAMPLE)
    scene = read_scene_config(path)
    assert scene.name == "brandenburg_gate" and scene.radius == 4.6 and scene.min_track_length == 10
    assert np.allclose(scene.origin, [0.568699, -0.0935532, 6.28958]) and scene.voxel_size == 0.25
    assert scene.eval_bbx.shape == (2, 3) and scene.eval_bbx[1, 0] == pytest.approx(48.60944366)
    assert scene.sfm_to_gt_scale == pytest.approx(2.0)
    mapped = scene.sfm_to_gt(np.array([[1.0, 0.0, 0.0], [0.0, 0.5, 1.0]]))
    assert np.allclose(mapped, [[389000.5, 5819002.25, 34.0], [388999.5, 5819000.25, 36.0]])


def test_every_key_is_optional_until_asked_for(tmp_path):
    path = tmp_path / "config.yaml"
    path.write_text("{name: mine, origin: [0, 0, 0], radius: 2}\n")
    scene = read_scene_config(path)
    assert scene.eval_bbx is None and scene.sfm2gt is None
    with pytest.raises(CpastUserError, match=r"config.yaml: no sfm2gt \(needed"):
        scene.sfm_to_gt(np.zeros((1, 3)))


@pytest.mark.parametrize("text, problem", [
    ("{origin: [0, 0, 0], radius: 2, eval_bbx: [[0, 0, 0], [1, 1]]}", "eval_bbx must be"),
    ("{eval_bbx: [[0, 0, 0], [1, -1, 1]]}", "first corner must be below"),
    ("{radius: -1}", "radius must be a positive number"),
    ("{origin: [0, 0]}", "origin must be 3 finite numbers"),
    ("{sfm2gt: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1]]}", "invertible"),
    ("{min_track_length: 2.5}", "whole number"),
    ("{name: x, radius: [", "not valid YAML at line 1"),
    ("- a list", "expected a mapping"),
])
def test_bad_config_names_the_file_and_the_key(tmp_path, text, problem):
    path = tmp_path / "config.yaml"
    path.write_text(text)
    with pytest.raises(CpastUserError, match=problem) as error:
        read_scene_config(path)
    assert str(error.value).startswith(str(path))
