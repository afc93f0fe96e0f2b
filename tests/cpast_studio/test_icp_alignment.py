"""ns-eval-mesh --refine-alignment: the similarity ICP that brings a roughly aligned mesh onto the gt."""

import numpy as np
import pytest
import trimesh

from cpast_studio.evaluation.icp_alignment import Similarity, fit_similarity
from cpast_studio.evaluation.mesh_metrics import evaluate_meshes
from cpast_studio.scripts.eval_mesh import EvalMesh, format_report
from cpast_studio.utils.errors import CpastUserError

WIDTH = 4.0
BOX = {"center": [0.0, 0.0, 1.0], "axes": np.eye(3).tolist(), "half_extents": [2.0, 1.5, 1.2]}


def rotation(axis, degrees):
    axis = np.asarray(axis, dtype=float) / np.linalg.norm(axis)
    return trimesh.transformations.rotation_matrix(np.radians(degrees), axis)[:3, :3]


def building():
    """A hall with a tower and an annex on a ground square: no symmetry an ICP could slide along."""
    parts = [trimesh.creation.box(extents=(3.0, 2.0, 1.6)).apply_translation((0.0, 0.0, 0.8)),
             trimesh.creation.box(extents=(0.8, 0.8, 2.4)).apply_translation((1.2, 0.5, 1.2)),
             trimesh.creation.box(extents=(1.0, 1.2, 0.8)).apply_translation((-1.6, -0.6, 0.4)),
             trimesh.creation.box(extents=(4.4, 3.4, 0.01)).apply_translation((0.0, 0.0, -0.005))]
    mesh = trimesh.util.concatenate(parts)
    for _ in range(3):
        mesh = mesh.subdivide()
    return mesh


def moved(mesh, similarity: Similarity):
    copy = mesh.copy()
    copy.apply_transform(similarity.matrix())
    return copy


def test_fit_similarity_recovers_a_known_similarity_and_never_a_reflection():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3))
    truth = Similarity(1.3, rotation((1, 2, 3), 40), np.array([0.5, -2.0, 1.0]))
    found = fit_similarity(points, truth.apply(points))
    assert found.scale == pytest.approx(1.3, abs=1e-9)
    np.testing.assert_allclose(found.rotation, truth.rotation, atol=1e-9)
    np.testing.assert_allclose(found.translation, truth.translation, atol=1e-9)
    mirrored = fit_similarity(points, points * np.array([1.0, 1.0, -1.0]))
    assert np.linalg.det(mirrored.rotation) == pytest.approx(1.0)


def test_a_mesh_off_by_a_similarity_is_brought_back_and_scored_as_the_gt():
    gt = building()
    off = Similarity(1.04, rotation((0.3, 1.0, 0.2), 1.5), np.array([0.06, -0.04, 0.03]))  # 4%, 1.5 deg, 2% of the width
    pred = moved(gt, off)
    kwargs = dict(relative_thresholds=(0.01,), width=WIDTH, num_samples=20_000, eval_box=BOX)
    as_given = evaluate_meshes(pred, gt, **kwargs)
    refined = evaluate_meshes(pred, gt, refine_alignment=True, **kwargs)
    assert as_given["f1"][0] < 60 and as_given["alignment"] is None
    assert refined["f1"][0] > 99
    alignment = refined["alignment"]
    assert alignment["scale"] == pytest.approx(1 / 1.04, abs=2e-4)
    assert alignment["rotation_deg"] == pytest.approx(1.5, abs=0.02)
    assert alignment["paired_share"] > 0.99 and alignment["median_shift"] > 0.01
    assert "alignment refined by ICP: scale 0.96" in format_report({"pred": "p", "gt": "g", **refined})


def test_an_aligned_mesh_stays_where_it_is():
    gt = building()
    refined = evaluate_meshes(gt.subdivide(), gt, relative_thresholds=(0.01,), width=WIDTH, num_samples=20_000,
                              eval_box=BOX, refine_alignment=True)
    assert refined["alignment"]["scale"] == pytest.approx(1.0, abs=1e-6)
    assert refined["alignment"]["rotation_deg"] < 1e-3
    assert refined["f1"][0] == 100.0


def test_a_mesh_far_from_the_gt_is_a_user_error():
    gt = building()
    above = moved(gt, Similarity(1.0, np.eye(3), np.array([0.0, 0.0, 10.0])))  # above the evaluation box
    with pytest.raises(CpastUserError, match="no predicted face inside the evaluated region"):
        evaluate_meshes(above, gt, relative_thresholds=(0.01,), width=WIDTH, num_samples=5_000, eval_box=BOX,
                        refine_alignment=True)
    floater = trimesh.creation.box(extents=(0.2, 0.2, 0.2)).apply_translation((-1.0, -0.5, 2.1))  # inside the box, 0.4 above the roof
    with pytest.raises(CpastUserError, match="not roughly aligned with the ground truth"):
        evaluate_meshes(floater, gt, relative_thresholds=(0.01,), width=WIDTH, num_samples=5_000, eval_box=BOX,
                        refine_alignment=True)


def test_refine_alignment_is_refused_with_neuralrecon_w_protocol(tmp_path):
    flags = EvalMesh(pred=tmp_path / "p.ply", gt=tmp_path / "g.ply", protocol="neuralrecon-w", refine_alignment=True)
    with pytest.raises(CpastUserError, match="--refine-alignment is for --protocol cpast"):
        flags.check_flags()
