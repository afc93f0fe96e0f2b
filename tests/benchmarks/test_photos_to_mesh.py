"""benchmarks/photos_to_mesh.py's score of a route's dense points: the share within 1% of the width
of the true surface, as the points lie and after their own similarity ICP."""

import json
import sys
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from photos_to_mesh import points_within  # noqa: E402

from cpast_studio.evaluation.icp_alignment import Similarity  # noqa: E402


def truth_folder(folder: Path) -> Path:
    """scene.json and gt_mesh.ply of a hall with a tower, 4 wide."""
    hall = trimesh.creation.box(extents=(3.0, 2.0, 1.6)).apply_translation((0.0, 0.0, 0.8))
    tower = trimesh.creation.box(extents=(0.8, 0.8, 2.4)).apply_translation((1.2, 0.5, 1.2))
    trimesh.util.concatenate([hall, tower]).export(folder / "gt_mesh.ply")
    box = {"center": [0.0, 0.0, 1.2], "axes": np.eye(3).tolist(), "half_extents": [2.0, 1.5, 1.2]}
    (folder / "scene.json").write_text(json.dumps({"building_width": 4.0, "eval_box": box}))
    return folder


def test_points_off_by_a_similarity_score_low_until_fitted(tmp_path):
    folder = truth_folder(tmp_path)
    surface, _ = trimesh.sample.sample_surface(trimesh.load(folder / "gt_mesh.ply"), 5_000, seed=0)
    rotation = trimesh.transformations.rotation_matrix(np.radians(1.0), (0.2, 0.3, 1.0))[:3, :3]
    points = Similarity(1.05, rotation, np.array([0.08, 0.0, -0.03])).apply(surface)  # 5% larger, 1 deg, 2% off
    scores = points_within(points, folder)
    assert scores["cameras"] < 50
    assert scores["icp"] > 99
    assert abs(scores["icp_scale"] - 1 / 1.05) < 1e-3
    assert points_within(surface, folder)["cameras"] == 100.0
