"""ns-eval-mesh: precision / recall / F1, crop, AUC and chromaticity scores on small synthetic meshes."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cpast_studio.evaluation.crop_region import CropBox, crop_mesh, read_eval_box
from cpast_studio.evaluation.mesh_metrics import SurfaceIndex, evaluate_meshes, load_mesh, threshold_auc
from cpast_studio.utils.errors import CpastUserError

REPO = Path(__file__).resolve().parents[2]
SAMPLES = 20_000
RED, STONE = (200, 40, 30, 255), (120, 115, 105, 255)


def box(side=2.0, subdivisions=3):
    """A box of edge `side` centered at the origin, subdivided so that halves can be cut off."""
    mesh = trimesh.creation.box(extents=(side, side, side))
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    return mesh


def red_capped_sphere():
    """An icosphere, stone-colored with a red cap (z > 0.5): a stand-in for a red dome."""
    sphere = trimesh.creation.icosphere(subdivisions=3)
    colors = np.where(sphere.vertices[:, 2:3] > 0.5, RED, STONE).astype(np.uint8)
    return trimesh.Trimesh(sphere.vertices, sphere.faces, vertex_colors=colors, process=False)


def recolored(mesh, colors):
    return trimesh.Trimesh(mesh.vertices, mesh.faces, vertex_colors=colors, process=False)


def test_identical_meshes_score_perfectly():
    gt = red_capped_sphere()
    metrics = evaluate_meshes(gt.copy(), gt, num_samples=SAMPLES)
    for name in ("precision", "recall", "f1"):
        assert metrics[name] == [100.0] * 3
        assert metrics["auc"][name] == pytest.approx(100.0)
    assert metrics["color"]["all"]["error"] == pytest.approx(0.0, abs=1e-9)
    assert metrics["color"]["colored"]["num_points"] > 0


def test_same_surface_with_another_triangulation_scores_perfectly():
    gt = box(subdivisions=0)
    metrics = evaluate_meshes(box(subdivisions=3), gt, thresholds=(1e-3,), num_samples=SAMPLES)
    assert metrics["precision"] == [100.0] and metrics["recall"] == [100.0]


def test_closest_points_match_brute_force():
    mesh = trimesh.util.concatenate([trimesh.creation.icosphere(subdivisions=2), box(side=0.8, subdivisions=0)])
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(500, 3))
    points = directions / np.linalg.norm(directions, axis=1, keepdims=True) * rng.uniform(0.2, 1.8, (500, 1))
    distances, _, _ = SurfaceIndex(mesh).closest_points(points, cap=0.5)
    repeated = points.repeat(len(mesh.faces), axis=0)  # [500 * f, 3]
    pairs = trimesh.triangles.closest_point(np.tile(mesh.triangles, (500, 1, 1)), repeated)
    brute = np.linalg.norm(pairs - repeated, axis=1).reshape(500, -1).min(axis=1)
    near = brute <= 0.5
    assert near.sum() > 100 and np.all(np.isinf(distances[~near]))
    np.testing.assert_allclose(distances[near], brute[near], atol=1e-9)


def test_box_offset_by_d_fails_below_d_and_passes_above():
    shift = 0.2  # every face moved outwards by `shift`: all distances lie in [shift, sqrt(3) * shift]
    gt = box()
    pred = box(side=2.0 + 2 * shift)
    metrics = evaluate_meshes(pred, gt, thresholds=(0.05, 0.5), num_samples=SAMPLES, crop_margin=None)
    assert metrics["precision"][0] < 1 and metrics["recall"][0] < 1
    assert metrics["precision"][1] > 99 and metrics["recall"][1] > 99


def test_half_missing_prediction_halves_recall_but_keeps_precision():
    gt = box()
    half = gt.submesh([np.flatnonzero(gt.triangles_center[:, 0] > 0)], append=True)
    metrics = evaluate_meshes(half, gt, thresholds=(0.05,), num_samples=SAMPLES)
    assert metrics["precision"][0] > 99
    assert metrics["recall"][0] == pytest.approx(50, abs=4)


def test_geometry_outside_the_crop_region_does_not_lower_precision():
    gt = box()
    floater = box(side=1.0, subdivisions=0).apply_translation((10.0, 0.0, 0.0))
    pred = trimesh.util.concatenate([box(), floater])
    cropped = evaluate_meshes(pred, gt, thresholds=(0.05,), num_samples=SAMPLES)
    uncropped = evaluate_meshes(pred, gt, thresholds=(0.05,), num_samples=SAMPLES, crop_margin=None)
    assert cropped["precision"][0] > 99
    assert cropped["crop"]["pred_area_kept"] == pytest.approx(24 / 30)
    assert uncropped["precision"][0] < 95


def ground(half, z=0.0, subdivisions=0, up=True):
    """A square of side 2 * half at height z, facing up (or down), of 2 triangles times 4^subdivisions."""
    corners = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    faces = [[0, 1, 2], [0, 2, 3]] if up else [[0, 2, 1], [0, 3, 2]]
    mesh = trimesh.Trimesh(corners, faces, process=False)
    for _ in range(subdivisions):
        mesh = mesh.subdivide()
    return mesh


def building_on_ground(ground_half, subdivisions):
    """A 2 x 2 x 2 box standing on a ground square at z = 0."""
    return trimesh.util.concatenate([box().apply_translation((0, 0, 1)), ground(ground_half, 0.0, subdivisions)])


BUILDING_BOX = {"center": [0.0, 0.0, 1.0], "axes": np.eye(3).tolist(), "half_extents": [1.0, 1.0, 1.0]}


def test_the_evaluation_box_scores_the_building_and_the_ground_next_to_it():
    """The gt's ground is 2 triangles 40 wide; the prediction has the ground near the building and,
    as a NeuS ground slab does, an underside below it: the box (plus its margin) scores neither the
    far ground nor the underside, and cuts the gt's large triangles at its boundary exactly."""
    gt = building_on_ground(20.0, subdivisions=0)
    pred = trimesh.util.concatenate([building_on_ground(3.0, subdivisions=4), ground(3.0, -1.0, 4, up=False)])
    boxed = evaluate_meshes(pred, gt, thresholds=(0.05,), width=2.0, num_samples=SAMPLES, eval_box=BUILDING_BOX)
    assert boxed["precision"][0] > 99 and boxed["recall"][0] > 99
    margin = 0.05 * 2.0
    kept_ground = (2 + 2 * margin) ** 2
    assert boxed["crop"]["gt_area_kept"] == pytest.approx((24 + kept_ground) / (24 + 40 ** 2), rel=1e-9)
    oriented = evaluate_meshes(pred, gt, thresholds=(0.05,), width=2.0, num_samples=SAMPLES)
    assert oriented["recall"][0] < 5  # the far ground, which the prediction lacks, dominates the gt


def test_clipped_faces_keep_interpolated_vertex_colors():
    square = ground(1.0)
    red = np.interp(square.vertices[:, 0], [-1, 1], [0, 200])  # red grows with x
    square = recolored(square, np.c_[red, np.zeros((4, 2)), np.full(4, 255)].astype(np.uint8))
    region = CropBox.from_json({"center": [0.5, 0, 0], "axes": np.eye(3).tolist(), "half_extents": [0.25, 2, 1]},
                               margin=0.0, source="test")
    cut = crop_mesh(square, region, max_edge=0.1, name="test")
    assert cut.area == pytest.approx(0.5 * 2)
    assert cut.vertices[:, 0].min() == pytest.approx(0.25) and cut.vertices[:, 0].max() == pytest.approx(0.75)
    expected = np.interp(cut.vertices[:, 0], [-1, 1], [0, 200])
    np.testing.assert_allclose(cut.visual.vertex_colors[:, 0], expected, atol=1)


def test_a_bad_evaluation_box_is_a_user_error(tmp_path):
    path = tmp_path / "box.json"
    path.write_text(json.dumps({**BUILDING_BOX, "axes": [[1, 0, 0], [1, 1, 0], [0, 0, 1]]}))
    with pytest.raises(CpastUserError, match="box.json.*orthonormal"):
        read_eval_box(path)
    path.write_text(json.dumps({"eval_box": {"center": [0, 0, 0]}}))
    with pytest.raises(CpastUserError, match="box.json.*half_extents"):
        read_eval_box(path)
    path.write_text(json.dumps({"building_width": 3.0}))
    assert read_eval_box(path) is None  # a scene.json without a box: the gt's oriented box is used


def test_auc_is_the_mean_over_interval_midpoints():
    # midpoints .125, .375, .625, .875 -> precision 0, 0, 100, 100 and recall 0, 100, 100, 100
    pred_distances, gt_distances = np.full(10, 0.5), np.full(10, 0.25)
    auc = threshold_auc(pred_distances, gt_distances, t_max=1.0, steps=4)
    assert auc["precision"] == pytest.approx(50.0)  # exactly the area under the step at 0.5
    assert auc["recall"] == pytest.approx(75.0)
    assert auc["f1"] == pytest.approx(50.0)  # F1 is 0 wherever precision is
    spread = threshold_auc(np.array([0.1, 0.3, 0.6, 2.0]), np.zeros(4), t_max=1.0, steps=2)
    assert spread["precision"] == pytest.approx((25 + 75) / 2) and spread["recall"] == pytest.approx(100)


def test_gray_prediction_scores_a_much_larger_chromaticity_error():
    gt = red_capped_sphere()
    colors = gt.visual.vertex_colors.astype(float)
    darker = recolored(gt, np.c_[0.6 * colors[:, :3], colors[:, 3]].astype(np.uint8))  # same chromaticity
    luminance = colors[:, :3] @ [0.299, 0.587, 0.114]
    gray = recolored(gt, np.c_[np.repeat(luminance[:, None], 3, axis=1), colors[:, 3]].astype(np.uint8))
    right = evaluate_meshes(darker, gt, num_samples=SAMPLES)["color"]
    wrong = evaluate_meshes(gray, gt, num_samples=SAMPLES)["color"]
    assert wrong["colored"]["error"] > 0.5 and wrong["colored"]["error"] > 20 * right["colored"]["error"]
    assert wrong["all"]["error"] > 5 * right["all"]["error"]
    assert wrong["colored"]["ratio"] == pytest.approx(1.0, abs=0.02)
    assert right["colored"]["ratio"] < 0.05
    assert 0 < wrong["colored"]["num_points"] < wrong["all"]["num_points"]


def test_uncolored_prediction_skips_the_color_score():
    metrics = evaluate_meshes(box(), box(), num_samples=1000)
    assert metrics["color"]["available"] is False


def test_point_cloud_is_a_user_error(tmp_path):
    path = tmp_path / "points.ply"
    trimesh.PointCloud(np.random.default_rng(0).random((20, 3))).export(path)
    with pytest.raises(CpastUserError, match="no faces"):
        load_mesh(path)


def run_cli(*args):
    command = [sys.executable, "-m", "cpast_studio.scripts.eval_mesh", *map(str, args)]
    return subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=120)


@pytest.mark.slow  # runs ns-eval-mesh: not in the fast subset
def test_cli_writes_parsable_json_and_reports_missing_files(tmp_path):
    gt_path, pred_path, output = tmp_path / "gt.ply", tmp_path / "pred.ply", tmp_path / "metrics.json"
    red_capped_sphere().export(gt_path)
    red_capped_sphere().export(pred_path)
    result = run_cli("--pred", pred_path, "--gt", gt_path, "--num-samples", 5000, "--output-path", output)
    assert result.returncode == 0, result.stderr
    metrics = json.loads(output.read_text())
    assert metrics["f1"] == [100.0] * 3 and metrics["color"]["all"]["error"] < 1e-9
    assert "precision" in result.stdout

    box_path = tmp_path / "box.json"
    box_path.write_text(json.dumps(BUILDING_BOX))
    building_on_ground(20.0, 0).export(gt_path)
    building_on_ground(3.0, 4).export(pred_path)
    result = run_cli("--pred", pred_path, "--gt", gt_path, "--eval-box", box_path, "--width", 2, "--output-path", output)
    assert result.returncode == 0, result.stderr
    metrics = json.loads(output.read_text())
    assert metrics["crop"]["region"] == f"evaluation box of {box_path} + margin" and min(metrics["recall"]) > 99
    assert "evaluation box" in result.stdout

    missing = tmp_path / "nowhere.ply"
    result = run_cli("--pred", missing, "--gt", gt_path)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and str(missing) in result.stderr
