"""Which surface points photos see: projection, the depth test against the surface, and the color
photos of a real COLMAP workspace (the six-color box: each color photo sees three faces)."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from box_scene import BOX_CENTER, BOX_HI, BOX_LO, COLOR_VIEWS, FACE_ALBEDO, FACE_NORMALS, GAMMA, make_box_scene
from cpast_studio.cameras.cameras import Cameras
from cpast_studio.evaluation.color_photos import read_color_photos
from cpast_studio.evaluation.mesh_metrics import color_scores
from cpast_studio.evaluation.photo_visibility import project, seen_by_photos

REPO = Path(__file__).resolve().parents[2]


def camera_at(centers, size=64, focal=50.0) -> Cameras:
    """Cameras at `centers` [c, 3] looking along +z (OpenCV axes), 64 x 64 px."""
    count = len(centers)
    poses = torch.zeros(count, 3, 4, dtype=torch.float64)
    poses[:, :, :3] = torch.eye(3, dtype=torch.float64)
    poses[:, :, 3] = torch.as_tensor(centers, dtype=torch.float64)
    full = lambda value: torch.full((count,), float(value))  # noqa: E731
    return Cameras(poses, full(focal), full(focal), full(size / 2), full(size / 2),
                   torch.full((count,), size), torch.full((count,), size), torch.zeros(count, 4))


def square(center_z: float, half: float) -> trimesh.Trimesh:
    vertices = np.array([[-half, -half, center_z], [half, -half, center_z], [half, half, center_z], [-half, half, center_z]])
    return trimesh.Trimesh(vertices, [[0, 1, 2], [0, 2, 3]], process=False)


def test_projection_is_the_pinhole_of_the_pose():
    cameras = camera_at([[1.0, 0.0, 0.0]])
    pixels, depth = project(np.array([[1.0, 0.0, 2.0], [2.0, 0.5, 4.0]]), cameras, 0)
    np.testing.assert_allclose(pixels, [[32, 32], [32 + 50 * 1 / 4, 32 + 50 * 0.5 / 4]])
    np.testing.assert_allclose(depth, [2, 4])


def test_a_square_in_front_hides_the_wall_behind_it_and_nothing_else():
    occluder = trimesh.util.concatenate([square(2.0, 0.5), square(4.0, 3.0)])  # a panel before a wall
    points = np.array([
        [0.0, 0.0, 4.0],    # on the wall behind the panel: hidden
        [1.5, 0.0, 4.0],    # on the wall beside it: seen
        [0.0, 0.0, 2.0],    # on the panel: seen
        [0.0, 0.0, 3.9],    # just in front of the wall but behind the panel: hidden
        [10.0, 0.0, 4.0],   # outside the picture
        [0.0, 0.0, -1.0],   # behind the camera
    ])
    counts = seen_by_photos(points, occluder, camera_at([[0.0, 0.0, 0.0]]), [0], tolerance=0.05)
    assert counts.tolist() == [0, 1, 1, 0, 0, 0]


def test_counts_add_up_over_the_photos_asked_about():
    occluder = trimesh.util.concatenate([square(2.0, 0.5), square(4.0, 3.0)])
    cameras = camera_at([[0.0, 0.0, 0.0], [2.5, 0.0, 0.0], [0.0, 0.0, 0.0]])  # the second looks past the panel
    point_behind_panel = np.array([[0.0, 0.0, 4.0]])
    assert seen_by_photos(point_behind_panel, occluder, cameras, [0, 1, 2], tolerance=0.05).tolist() == [1]
    assert seen_by_photos(point_behind_panel, occluder, cameras, [], tolerance=0.05).tolist() == [0]


def test_color_rows_split_the_scores_by_what_a_color_photo_sees():
    gt = np.array([[0.6, 0.2, 0.2]] * 2 + [[0.2, 0.6, 0.2]] * 2)  # red where seen, green where not
    pred = np.array([[0.6, 0.2, 0.2]] * 2 + [[0.6, 0.2, 0.2]] * 2)  # red everywhere: the seen part is right
    seen = np.array([True, True, False, False])
    scores = color_scores(gt, pred, np.ones(4, dtype=bool), 1.0, seen_by_color=seen)
    assert scores["seen_by_color"]["error"] == 0 and scores["seen_by_color"]["num_points"] == 2
    assert scores["gray_only"]["error"] == pytest.approx(0.8) and scores["gray_only"]["num_points"] == 2
    assert "seen_by_color" not in color_scores(gt, pred, np.ones(4, dtype=bool), 1.0)


@pytest.fixture(scope="module")
def box_workspace(tmp_path_factory):
    scene = make_box_scene(tmp_path_factory.mktemp("box") / "workspace")
    local = trimesh.creation.box(bounds=np.stack([BOX_LO, BOX_HI]))
    for _ in range(3):
        local = local.subdivide()
    world = trimesh.Trimesh(scene.world.points(local.vertices), local.faces, process=False)
    face = np.argmax(local.vertex_normals @ FACE_NORMALS.T, axis=1)
    world.visual.vertex_colors = np.c_[np.round(255 * FACE_ALBEDO[face] ** (1 / GAMMA)), np.full(len(face), 255)].astype(np.uint8)
    return scene, world


def test_each_face_of_the_box_is_seen_by_the_one_color_photo_on_its_side(box_workspace):
    scene, box_mesh = box_workspace
    photos = read_color_photos(scene.root, "cpast-colmap")
    assert sorted(photos.color_indices.tolist()) == sorted(COLOR_VIEWS)
    half = (BOX_HI - BOX_LO) / 2
    face_centers = scene.world.points(BOX_CENTER + FACE_NORMALS * half)  # [6, 3]
    tolerance = 0.01 * float(np.max(BOX_HI - BOX_LO)) * scene.world.scale
    counts = photos.seen_by(face_centers, box_mesh, tolerance)
    assert counts.tolist() == [1] * 6  # view 1 sees +x, +y, +z; view 5 the others; the box hides the rest


def test_a_runs_own_training_photos_are_its_subset_with_its_gray_flags(box_workspace, tmp_path):
    import copy

    from cpast_studio.evaluation.color_photos import read_run_color_photos
    from cpast_studio.utils.config_io import save_config
    from method_configs import cpast_fast

    scene, box_mesh = box_workspace
    config = copy.deepcopy(cpast_fast.config)
    config.data = config.pipeline.datamanager.dataparser.data = scene.root
    config.pipeline.datamanager.dataparser.train_image_names = ["view_00.png", "view_01.png", "view_02.png"]
    save_config(config, tmp_path / "config.yml")
    photos = read_run_color_photos(tmp_path / "config.yml")
    assert len(photos.cameras) == 3 and photos.color_indices.tolist() == [1]  # view 1, the one color photo of the three
    half = (BOX_HI - BOX_LO) / 2
    face_centers = scene.world.points(BOX_CENTER + FACE_NORMALS * half)  # [6, 3]
    tolerance = 0.01 * float(np.max(BOX_HI - BOX_LO)) * scene.world.scale
    assert photos.seen_by(face_centers, box_mesh, tolerance).tolist() == [1, 0, 1, 0, 1, 0]  # +x, +y, +z: view 5 is not in the run


@pytest.mark.slow  # runs ns-eval-mesh
def test_ns_eval_mesh_with_the_workspace_writes_both_rows(box_workspace, tmp_path):
    scene, box_mesh = box_workspace
    mesh_path = tmp_path / "box.ply"
    box_mesh.export(mesh_path)
    output = tmp_path / "metrics.json"
    command = [sys.executable, "-m", "cpast_studio.scripts.eval_mesh", "--pred", str(mesh_path), "--gt", str(mesh_path),
               "--data", str(scene.root), "--num-samples", "3000", "--output-path", str(output)]
    result = subprocess.run(command, capture_output=True, text=True, cwd=REPO, timeout=300)
    assert result.returncode == 0, result.stderr
    assert "seen_by_color" in result.stdout and "gray_only" in result.stdout
    color = json.loads(output.read_text())["color"]
    assert color["seen_by_color"]["num_points"] + color["gray_only"]["num_points"] == color["all"]["num_points"]
    assert color["seen_by_color"]["num_points"] > 0.9 * color["all"]["num_points"]  # both color photos see all six faces
    assert color["seen_by_color"]["error"] == pytest.approx(0, abs=1e-6)  # the prediction is the gt
