"""The generator's photo set for SfM (--textured --photos-only): a plain folder of photos and
masks with the truth kept apart, weathered stone that is a function of the surface point, and
the third building."""

import json
import subprocess
import sys
from pathlib import Path

import cv2  # noqa: F401  (cv2 before pycolmap: pycolmap 4.2.1 first breaks PNG writes)
import numpy as np
import pycolmap
import pytest

REPO = Path(__file__).resolve().parents[1]
GENERATOR = REPO / "examples" / "make_synthetic_scene.py"
sys.path.insert(0, str(GENERATOR.parent))

from synthetic.buildings import BUILDINGS  # noqa: E402
from synthetic.materials import Material  # noqa: E402
from synthetic.views import ONE_CAMERA_MODEL, sample_views  # noqa: E402
from synthetic.weathering import JITTER, WeatheredMaterial, irregular_cells, value_noise, weather_building  # noqa: E402


@pytest.fixture(scope="module")
def photo_set(tmp_path_factory):
    output = tmp_path_factory.mktemp("photo set") / "scans"
    command = [sys.executable, str(GENERATOR), "--output", str(output), "--scene", "town_hall", "--seed", "2",
               "--num-views", "5", "--textured", "--photo-size", "240", "300", "--supersample", "1",
               "--photos-only", "--sparse-points", "200", "--occluded-fraction", "0.4"]
    subprocess.run(command, check=True, capture_output=True, timeout=300)
    return output


def test_photos_only_is_a_folder_of_photos_with_the_truth_beside_it(photo_set):
    assert sorted(path.name for path in photo_set.iterdir()) == ["photos", "truth"]
    photos = sorted(path.name for path in (photo_set / "photos").iterdir() if path.is_file())
    masks = sorted(path.name for path in (photo_set / "photos" / "masks").iterdir())
    assert len(photos) == 5 and masks and all(mask[:-4] in photos for mask in masks)
    assert sorted(path.name for path in (photo_set / "truth").iterdir()) == ["gt_mesh.ply", "scene.json", "sparse"]
    truth = pycolmap.Reconstruction(str(photo_set / "truth" / "sparse" / "0"))
    assert sorted(image.name for image in truth.images.values()) == photos
    for image in truth.images.values():
        camera = truth.cameras[image.camera_id]
        photo = cv2.imdecode(np.fromfile(str(photo_set / "photos" / image.name), np.uint8), cv2.IMREAD_UNCHANGED)
        assert photo.shape[:2] == (camera.height, camera.width) and 240 <= max(photo.shape[:2]) <= 300
    metadata = json.loads((photo_set / "truth" / "scene.json").read_text(encoding="utf-8"))
    assert metadata["scene"] == "town_hall" and sorted(metadata["masked_images"]) == [mask[:-4] for mask in masks]
    assert {"grain_size", "dust", "gradient"} <= set(metadata["images"][0]["style"])


def test_weathered_stone_is_a_function_of_the_point():
    """The same surface point has the same albedo in every call (every photo sees one stone)."""
    rng = np.random.default_rng(0)
    wall = WeatheredMaterial(Material((0.8, 0.7, 0.54), "ashlar", {"course": 0.6, "block": 1.3, "contrast": 0.16}),
                             offset=np.zeros(3), key=3)
    points = np.c_[rng.uniform(-10, 10, 500), np.full(500, -5.0), rng.uniform(1, 10, 500)]  # a wall facing -y
    normals = np.tile([0.0, -1.0, 0.0], (500, 1))
    assert np.array_equal(wall.albedo(points, normals), wall.albedo(points[::-1].copy(), normals)[::-1])


def test_courses_and_blocks_vary_in_size_and_tile_the_wall():
    """Unlike the demo's ashlar (one course height, one block length), cells of irregular_cells
    differ in length, and every point lies inside the cell it is given."""
    x = np.linspace(-20, 20, 4001)
    index, position, length = irregular_cells(x, 0.6, np.zeros_like(x))
    assert ((position >= 0) & (position < length)).all()
    lengths = np.unique(np.round(length, 6))
    assert len(lengths) > 40 and lengths.min() > 0.6 * (1 - 2 * JITTER) - 1e-9 and lengths.max() < 0.6 * (1 + 2 * JITTER)
    assert np.all(np.diff(index) >= 0) and np.all(np.diff(index) <= 1)


def test_value_noise_is_smooth_and_spans_its_range():
    rng = np.random.default_rng(1)
    points = rng.uniform(-50, 50, (20000, 3))
    noise = value_noise(points, 2.0)
    assert 0 <= noise.min() and noise.max() <= 1 and noise.std() > 0.1
    nearby = value_noise(points + 0.01, 2.0)
    assert np.abs(nearby - noise).max() < 0.05  # 1 cm moves the value little: no per-point noise


def test_every_building_can_be_weathered_and_the_town_hall_has_its_parts():
    for make in BUILDINGS.values():
        building = weather_building(make(), np.random.default_rng(0))
        assert all(isinstance(solid.material, WeatheredMaterial) for solid in building.solids)
        assert any(solid.material.signs for solid in building.solids)  # large walls carry signs
    parts = {solid.part for solid in BUILDINGS["town_hall"]().solids}
    assert {"body", "pavilion", "tower", "tower_roof", "clock", "roof", "plaza"} <= parts


def test_one_camera_gives_every_view_the_same_intrinsics_and_its_own_camera_id():
    building = BUILDINGS["theater"]()
    views = sample_views(np.random.default_rng(0), building, 12, (800, 1600), one_camera=True)
    assert [view.camera.camera_id for view in views] == list(range(1, 13))  # the writer's camera_id == image_id
    assert {view.camera.model.name for view in views} == {ONE_CAMERA_MODEL}
    assert {(view.camera.width, view.camera.height) for view in views} == {(views[0].camera.width, views[0].camera.height)}
    assert all(np.array_equal(view.camera.params, views[0].camera.params) for view in views)
    fx, fy, cx, cy, *distortion = views[0].camera.params
    assert fx != fy and cx != views[0].camera.width / 2 and any(distortion)  # a real lens, not an ideal one
    varied = sample_views(np.random.default_rng(0), building, 12, (800, 1600))
    assert len({view.camera.model.name for view in varied}) == 5 and len({view.camera.params[0] for view in varied}) == 12
