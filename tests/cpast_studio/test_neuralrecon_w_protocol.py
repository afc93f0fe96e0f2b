"""ns-eval-mesh --protocol neuralrecon-w: hand-computed cases (a plane against a shifted plane, a
known similarity, the SfM crop's voxels) and agreement with an independent, literal version of
NeuralRecon-W's script (benchmarks/neuralrecon_w_reference.py) on a generated Heritage-Recon scene."""

import json
import sys

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from benchmarks.neuralrecon_w_reference import reference_eval
from cpast_studio.evaluation.mesh_metrics import precision_recall_f1
from cpast_studio.evaluation.neuralrecon_w import evaluate_neuralrecon_w, load_gt_points, strict_scores
from cpast_studio.evaluation.scene_config import read_scene_config
from cpast_studio.evaluation.sfm_crop import voxel_mask
from cpast_studio.scripts import eval_mesh as eval_mesh_script

AUC = (0.01, 1.0, 0.01)
GEOREFERENCE = np.array([389_000.0, 5_819_000.0, 34.0])


def write_config(path, eval_bbx, sfm2gt=np.eye(4)):
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in sfm2gt)
    box = ", ".join("[" + ", ".join(repr(float(v)) for v in corner) + "]" for corner in eval_bbx)
    path.write_text(f"{{name: test, eval_bbx: [{box}], sfm2gt: [{rows}]}}\n")
    return read_scene_config(path)


def square(z, size=10.0):
    """Two triangles: the square [0, size]^2 at height z."""
    vertices = [[0, 0, z], [size, 0, z], [size, size, z], [0, size, z]]
    return trimesh.Trimesh(vertices, [[0, 1, 2], [0, 2, 3]], process=False)


def grid_points(spacing, size=10.0):
    axis = np.arange(0.0, size + spacing / 2, spacing)
    x, y = np.meshgrid(axis, axis)
    return np.stack([x.ravel(), y.ravel(), np.zeros(x.size)], axis=1)


def test_distances_count_strictly_below_the_threshold_as_theirs():
    distances = np.array([0.1, 0.2, 0.3, 0.4])
    thresholds = np.array([0.1, 0.2, 0.35])
    precision, recall, _ = strict_scores(distances, distances[:2], thresholds)
    assert precision.tolist() == [0.0, 25.0, 75.0] and recall.tolist() == [0.0, 50.0, 100.0]
    assert precision_recall_f1(distances, distances, thresholds)[0].tolist() == [25.0, 50.0, 75.0]  # cpast's: <=


def test_a_plane_against_the_same_plane_shifted_by_30_cm(tmp_path):
    """gt: a 5 cm grid on z = 0; prediction: the square at z = 0.3. Every prediction sample is
    0.3 to sqrt(0.3^2 + 0.05^2 / 2) = 0.302 from the gt: P = 0 below 0.3 m and 100 above 0.31;
    the gt points have a sample within 8 cm (in the plane) but for ~1e-3 of them. The AUC over
    0.01..0.99 then counts 69 of its 99 thresholds: 69.7."""
    scene = write_config(tmp_path / "config.yaml", [[-1, -1, -1], [11, 11, 1]])
    gt = grid_points(0.05)
    metrics = evaluate_neuralrecon_w(square(0.3), gt, scene, [0.25, 0.3, 0.31, 0.35, 0.5], AUC)
    assert metrics["precision"] == [0.0, 0.0, 100.0, 100.0, 100.0]
    assert metrics["recall"][:2] == [0.0, 0.0] and metrics["recall"][2] > 99.5 and metrics["recall"][3:] == [100.0, 100.0]
    assert metrics["f1"][3:] == [100.0, 100.0]
    assert metrics["auc"]["precision"] == pytest.approx(100 * 69 / 99, abs=1e-9)
    assert metrics["auc"]["f1"] == pytest.approx(100 * 69 / 99, abs=0.01)
    assert metrics["points"]["pred_samples"] == metrics["points"]["gt_in_box"] == len(gt)


def test_the_prediction_is_cropped_to_the_box_and_sampled_as_densely_as_the_gt(tmp_path):
    """Half of a 10 m square lies outside the box: only its inside half is sampled, with as many
    points as the gt has in the box, and gt points outside the box do not count."""
    scene = write_config(tmp_path / "config.yaml", [[-0.01, -0.01, -1], [5.01, 10.01, 1]])
    gt_all = grid_points(0.05)
    gt = gt_all[np.all((gt_all >= scene.eval_bbx[0]) & (gt_all <= scene.eval_bbx[1]), axis=1)]
    fine = square(0.0).subdivide().subdivide().subdivide()  # 2.5 m triangles: those left of x = 5 are kept
    metrics = evaluate_neuralrecon_w(fine, gt, scene, [0.2], AUC)
    assert metrics["points"]["pred_area_in_box"] == pytest.approx(50.0)
    assert metrics["points"]["pred_samples"] == len(gt) == 101 * 201
    assert metrics["precision"] == [100.0] and metrics["recall"] == [100.0]


def box_lidar(rng, spacing=0.05):
    """A 12 x 8 x 6 m box and points on its surface about `spacing` apart, in the gt frame."""
    box = trimesh.creation.box(extents=[12, 8, 6]).subdivide().subdivide()
    points, _ = trimesh.sample.sample_surface(box, int(box.area / spacing**2), seed=int(rng.integers(2**31)))
    return box, points


def test_a_known_similarity_maps_the_prediction_onto_a_georeferenced_gt(tmp_path):
    """The gt box 389 km / 5819 km from the origin; the prediction is the same box in an SfM frame
    (scale 0.2, any rotation, any offset). With that similarity as sfm2gt it scores as the box
    itself in the gt frame; without the scale it misses."""
    rng = np.random.default_rng(3)
    box, points = box_lidar(rng)
    gt_from_box = np.eye(4)
    gt_from_box[:3, :3] = Rotation.from_euler("z", 37, degrees=True).as_matrix()
    gt_from_box[:3, 3] = GEOREFERENCE
    sfm_from_gt = np.eye(4)
    sfm_from_gt[:3, :3] = 0.2 * Rotation.random(random_state=4).as_matrix()
    sfm_from_gt[:3, 3] = [-3.0, 11.0, 7.5]
    gt_points = points @ gt_from_box[:3, :3].T + gt_from_box[:3, 3]
    corners = trimesh.transform_points(box.vertices, gt_from_box)
    box_in_gt = [corners.min(axis=0) - 0.5, corners.max(axis=0) + 0.5]
    in_sfm = box.copy().apply_transform(sfm_from_gt @ gt_from_box)

    mapped = evaluate_neuralrecon_w(in_sfm, gt_points, write_config(tmp_path / "a.yaml", box_in_gt, np.linalg.inv(sfm_from_gt)), [0.01, 0.05, 0.1], AUC)
    direct = evaluate_neuralrecon_w(box.copy().apply_transform(gt_from_box), gt_points, write_config(tmp_path / "b.yaml", box_in_gt), [0.01, 0.05, 0.1], AUC)
    unscaled = np.linalg.inv(sfm_from_gt)
    unscaled[:3, :3] /= 5.0
    missed = evaluate_neuralrecon_w(in_sfm, gt_points, write_config(tmp_path / "c.yaml", box_in_gt, unscaled), [0.1], AUC)

    for key in ("precision", "recall", "f1"):
        assert mapped[key] == pytest.approx(direct[key], abs=0.02)
    assert mapped["f1"][2] > 99.0 and mapped["f1"][0] < 60.0  # 1 cm: under the 5 cm sampling
    assert missed["points"]["pred_samples"] == 0 and missed["f1"] == [0.0]


def test_the_sfm_crop_uses_their_voxel_grid_on_the_boxs_largest_side():
    """Box [0, 10] x [0, 4] x [0, 4]: their grid is a 10 m cube around the box's center (origin
    (0, -3, -3)) in floor(10 / 2.5) = 4 cells of 2.5 m; an SfM point at (1, 0, 0) is in cell
    (0, 1, 1), which holds y and z in [-0.5, 2), so (2, 1.9, 1.9) is kept and (2, 2.1, 1) is not."""
    box = np.array([[0.0, 0.0, 0.0], [10.0, 4.0, 4.0]])
    anchors = np.array([[1.0, 0.0, 0.0], [40.0, 40.0, 40.0]])  # the second is outside the grid
    points = np.array([[2.0, 1.9, 1.9], [2.0, 2.1, 1.0], [2.6, 1.0, 1.0], [0.0, 0.0, 0.0]])
    assert voxel_mask(points, anchors, 2.5, box).tolist() == [True, False, False, True]


@pytest.fixture(scope="module")
def jittered_prediction(heritage_scene, tmp_path_factory):
    """The scene's gt mesh (COLMAP frame) with 20 cm of noise on its vertices and 20% of its faces
    gone: a mesh that scores in the middle of the range at 0.1-0.3 m."""
    mesh = trimesh.load(heritage_scene / "gt_mesh.ply", process=False)
    scale = json.loads((heritage_scene / "scene.json").read_text())["world_transform"]["scale"]  # world units per metre
    rng = np.random.default_rng(0)
    mesh = mesh.subdivide_to_size(0.5 * scale)
    vertices = mesh.vertices + rng.normal(scale=0.2 * scale, size=mesh.vertices.shape)
    faces = mesh.faces[rng.random(len(mesh.faces)) > 0.2]
    path = tmp_path_factory.mktemp("pred") / "jittered.ply"
    trimesh.Trimesh(vertices, faces, process=False).export(path)
    return path


@pytest.mark.parametrize("sfm_crop", [False, True])
def test_agrees_with_an_independent_version_of_their_script(heritage_scene, jittered_prediction, sfm_crop, tmp_path, monkeypatch):
    """ns-eval-mesh itself (the contract's command line) against benchmarks/neuralrecon_w_reference.py:
    within 1.5 F1 points at every threshold and for the AUC, with and without the SfM crop."""
    output = tmp_path / "metrics.json"
    args = ["--protocol", "neuralrecon-w", "--pred", jittered_prediction, "--gt", heritage_scene / "theater.ply",
            "--scene-config", heritage_scene / "config.yaml", "--thresholds", 0.1, 0.2, 0.3, "--output-path", output]
    crop = dict(sfm_path=heritage_scene / "dense" / "sparse", track_length=3, reproj_error=2.0, voxel_size=1.0) if sfm_crop else {}
    if sfm_crop:
        args += ["--sfm-crop", heritage_scene / "dense" / "sparse"]  # config.yaml: min_track_length 3, 1 m voxels
    monkeypatch.setattr(sys, "argv", ["ns-eval-mesh", *map(str, args)])
    eval_mesh_script.entrypoint()
    ours = json.loads(output.read_text())
    theirs = reference_eval(jittered_prediction, heritage_scene / "theater.ply", heritage_scene / "config.yaml", [0.1, 0.2, 0.3], **crop)

    assert ours["protocol"] == "neuralrecon-w" and {"thresholds", "precision", "recall", "f1", "auc"} <= set(ours)
    assert 10 < ours["f1"][0] < 60 < ours["f1"][2] < 99  # scores across the range, not a trivial case
    assert np.abs(np.array(ours["f1"]) - theirs["f1"]).max() < 1.5
    assert abs(ours["auc"]["f1"] - theirs["auc"]["f1"]) < 1.5
    if sfm_crop:
        assert ours["points"]["gt_scored"] == theirs["num_gt"] and ours["points"]["gt_scored"] < ours["points"]["gt_in_box"]


def test_a_gt_mesh_scores_like_the_points_sampled_from_it(tmp_path):
    scene = write_config(tmp_path / "config.yaml", [[-1, -1, -1], [11, 11, 1]])
    points, description = load_gt_points(_export(square(0.0), tmp_path / "gt.ply"), scene.eval_bbx, 40_000, seed=1)
    assert description["kind"] == "mesh" and len(points) == 40_000 and description["area_in_box"] == pytest.approx(100.0)
    from_mesh = evaluate_neuralrecon_w(square(0.3), points, scene, [0.35], AUC)
    from_grid = evaluate_neuralrecon_w(square(0.3), grid_points(0.05), scene, [0.35], AUC)
    assert from_mesh["f1"] == from_grid["f1"] == [100.0]


def _export(mesh, path):
    mesh.export(path)
    return path


@pytest.mark.parametrize("config_text, extra, problem", [
    (None, [], "--protocol neuralrecon-w needs --scene-config"),
    ("{name: x, sfm2gt: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}", [], "no eval_bbx"),
    ("{eval_bbx: [[0, 0, 0], [1, 1, 1]]}", [], "no sfm2gt"),
    ("{eval_bbx: [[100, 100, 100], [101, 101, 101]], sfm2gt: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}",
     [], "none of its 4 points is inside eval_bbx"),
    ("{eval_bbx: [[-1, -1, -1], [11, 11, 1]], sfm2gt: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}",
     ["--sfm-crop", "nowhere"], "no min_track_length (needed for --sfm-crop, or give it with --sfm-crop-track-length)"),
    ("{eval_bbx: [[-1, -1, -1], [11, 11, 1]], sfm2gt: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]}",
     ["--sfm-crop", "nowhere", "--sfm-crop-track-length", "3", "--sfm-crop-voxel-size", "1"], "nowhere: no such COLMAP model folder"),
])
def test_bad_neuralrecon_w_input_is_one_line(tmp_path, monkeypatch, capsys, config_text, extra, problem):
    trimesh.PointCloud(grid_points(5.0)[:4]).export(tmp_path / "lidar.ply")
    _export(square(0.0), tmp_path / "mesh.ply")
    args = ["--protocol", "neuralrecon-w", "--pred", tmp_path / "mesh.ply", "--gt", tmp_path / "lidar.ply", *extra]
    if config_text is not None:
        (tmp_path / "config.yaml").write_text(config_text)
        args += ["--scene-config", tmp_path / "config.yaml"]
    monkeypatch.setattr(sys, "argv", ["ns-eval-mesh", *map(str, args)])
    with pytest.raises(SystemExit) as exit_info:
        eval_mesh_script.entrypoint()
    assert exit_info.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and problem in errors[0]


def test_the_default_protocol_says_it_is_cpast(tmp_path, monkeypatch):
    _export(trimesh.creation.box(extents=[10, 10, 1]), tmp_path / "gt.ply")
    _export(trimesh.creation.box(extents=[10, 10, 1.02]), tmp_path / "pred.ply")
    monkeypatch.setattr(sys, "argv", ["ns-eval-mesh", "--pred", str(tmp_path / "pred.ply"), "--gt", str(tmp_path / "gt.ply"),
                                      "--num-samples", "2000"])
    eval_mesh_script.entrypoint()
    metrics = json.loads((tmp_path / "pred_metrics.json").read_text())
    assert metrics["protocol"] == "cpast" and {"thresholds", "precision", "recall", "f1", "auc"} <= set(metrics)
