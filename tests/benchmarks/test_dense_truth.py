"""benchmarks/dense_truth.py, the ground truth the dense benchmark scores against: the depth
maps of a mesh, and the accuracy and coverage of points, on shapes whose answers are known."""

import sys
from pathlib import Path

import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from dense_truth import accuracy, coverage, gt_depth_map  # noqa: E402

INTRINSICS = np.array([[50.0, 0.0, 32.0], [0.0, 50.0, 24.0], [0.0, 0.0, 1.0]])


def square(z: float, half: float) -> trimesh.Trimesh:
    """A square facing the camera at depth z (two triangles)."""
    vertices = np.array([[-half, -half, z], [half, -half, z], [half, half, z], [-half, half, z]])
    return trimesh.Trimesh(vertices, np.array([[0, 1, 2], [0, 2, 3]]), process=False)


def test_depth_map_of_a_square_and_the_nearer_of_two():
    identity = np.hstack([np.eye(3), np.zeros((3, 1))])
    far, near = square(4.0, 10.0), square(2.0, 0.2)  # near covers |x|, |y| <= 0.2 * 50 / 2 = 5 px around the center
    depth = gt_depth_map(trimesh.util.concatenate([far, near]), INTRINSICS, identity, 64, 48)
    assert depth.shape == (48, 64)
    assert np.allclose(depth[24, 32], 2.0) and np.allclose(depth[0, 0], 4.0) and np.allclose(depth[24, 40], 4.0)
    assert np.isclose((depth == 2.0).sum(), 10 * 10, atol=22)  # the near square's 10 x 10 pixels (edges either way)


def test_depth_map_of_a_slanted_plane_is_exact_and_empty_behind_the_camera():
    tilted = trimesh.Trimesh(np.array([[-5, -5, 2.0], [5, -5, 6.0], [5, 5, 6.0], [-5, 5, 2.0]]), np.array([[0, 1, 2], [0, 2, 3]]))
    behind = np.hstack([np.diag([-1.0, 1.0, -1.0]), np.zeros((3, 1))])  # the camera turned around
    identity = np.hstack([np.eye(3), np.zeros((3, 1))])
    depth = gt_depth_map(tilted, INTRINSICS, identity, 64, 48)
    x = (np.arange(64) + 0.5 - 32) / 50  # ray slopes; plane z = 4 + 0.4 X, X = x z
    assert np.allclose(depth[10], 4.0 / (1.0 - 0.4 * x), rtol=1e-5)
    assert np.isinf(gt_depth_map(tilted, INTRINSICS, behind, 64, 48)).all()


def test_accuracy_and_coverage_count_points_by_distance():
    plane = square(0.0, 1.0)
    points = np.array([[0.0, 0.0, 0.001], [0.5, 0.5, -0.004], [0.2, 0.1, 0.03]])
    thresholds = np.array([0.002, 0.01])
    assert np.allclose(accuracy(points, plane, thresholds), [100 / 3, 200 / 3])
    samples = np.array([[0.0, 0.0, 0.0], [0.5, 0.5, 0.0], [-0.9, -0.9, 0.0], [0.21, 0.1, 0.0]])
    assert np.allclose(coverage(points, samples, thresholds), [25.0, 50.0])
    assert np.allclose(coverage(np.zeros((0, 3)), samples, thresholds), [0.0, 0.0])
