"""ns-process-data images on rendered photos of a textured corner (floor and two walls): the
poses it recovers match the true ones up to a similarity, masks are honored, and the workspace
is what the dataparser reads.

Why not the demo scene's photos: they are 160-320 px wide, 90% grainy and blurred, of a
low-contrast facade from up to 230 degrees apart with unknown focal lengths. SIFT finds 90-840
features per photo and verifies 21 of the 780 pairs, so COLMAP poses 2 of the 40 photos; with
relaxed thresholds 110 pairs verify but ~40% of their matches are wrong (by the true poses)."""

import shutil
import subprocess
import sys
from pathlib import Path

import cv2  # noqa: F401 - before anything imports pycolmap
import numpy as np
import pycolmap
import pytest

from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_dataparser.process_data import command, dense
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_io import read_mask, write_image

pytestmark = pytest.mark.slow  # runs COLMAP's SfM on a scene: not in the fast subset (docs/dependencies.md)

SIDE = 10.0  # the floor z=0 and the walls x=0 and y=0 span [0, SIDE] in world units
TEXELS = 1024  # texture pixels along SIDE
NUM_VIEWS = 10
SIZES = ((480, 360), (400, 400), (360, 480))  # (width, height): photos of different cameras
MASKED = "img_03.png"
NAMES = ["Théâtre 1908 vue 0.png", "carte postale 1.jpg", "fonds Dupont/épreuve 2.png"] + [
    f"img_{i:02d}.{'jpg' if i % 4 == 1 else 'png'}" for i in range(3, NUM_VIEWS)
]
FLAGS = ("--max-image-size", "400", "--max-num-features", "2000")  # small and fast; photos are shrunk for SIFT


def plane_texture(rng) -> np.ndarray:
    """[TEXELS, TEXELS] float32 gray: noise at three scales under random discs and bars."""
    texture = sum(cv2.resize(rng.random((cells, cells), dtype=np.float32), (TEXELS, TEXELS), interpolation=cv2.INTER_CUBIC)
                  for cells in (8, 32, 128))
    texture = 40 + 160 * (texture - texture.min()) / np.ptp(texture)
    for _ in range(600):
        x, y = (int(v) for v in rng.integers(0, TEXELS, 2))
        size, shade = int(rng.integers(4, 40)), int(rng.integers(0, 256))
        if rng.random() < 0.5:
            cv2.circle(texture, (x, y), size, shade, -1)
        else:
            cv2.rectangle(texture, (x, y), (x + size, y + size // 2), shade, -1)
    return texture


def render(camera, cam_from_world: np.ndarray, textures, supersample: int = 1) -> np.ndarray:
    """uint8 [H, W]: the nearest textured plane along each pixel's ray (through the camera's
    distortion), the sky elsewhere; pixel centers at +0.5 like COLMAP."""
    width, height = camera.width * supersample, camera.height * supersample
    u, v = np.meshgrid((np.arange(width) + 0.5) / supersample, (np.arange(height) + 0.5) / supersample)
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)  # [N, 2]
    rotation, translation = cam_from_world[:, :3], cam_from_world[:, 3]
    directions = np.c_[camera.cam_from_img(pixels), np.ones(len(pixels))] @ rotation  # [N, 3] world
    origin = -rotation.T @ translation
    nearest, value = np.full(len(pixels), np.inf), np.full(len(pixels), 210.0, np.float32)
    for axis, texture in enumerate(textures):  # the plane where coordinate `axis` is 0
        with np.errstate(divide="ignore", invalid="ignore"):
            distance = -origin[axis] / directions[:, axis]
        texel = (origin + distance[:, None] * directions)[:, [a for a in range(3) if a != axis]] * (TEXELS / SIDE)
        hit = (distance > 0) & (distance < nearest) & np.all((texel >= 0) & (texel < TEXELS - 1), axis=1)
        maps = [texel[:, i].astype(np.float32).reshape(height, width) for i in (0, 1)]
        nearest[hit], value[hit] = distance[hit], cv2.remap(texture, *maps, cv2.INTER_LINEAR).ravel()[hit]
    image = cv2.resize(value.reshape(height, width), (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    return np.clip(image, 0, 255).astype(np.uint8)


def corner_views(rng):
    """(camera, cam_from_world [3, 4]) per view: around the corner's inside over 50 degrees,
    each with its own focal length, principal point and radial distortion."""
    target = np.array([SIDE / 3, SIDE / 3, SIDE / 5])
    views = []
    for index, azimuth in enumerate(np.deg2rad(np.linspace(20, 70, NUM_VIEWS))):
        elevation, distance = np.deg2rad(rng.uniform(25, 40)), rng.uniform(1.3, 1.6) * SIDE
        center = target + distance * np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
        forward = target + rng.normal(0, 0.3, 3) - center
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])  # rows: x right, y down, z forward
        width, height = SIZES[index % len(SIZES)]
        focal = rng.uniform(0.9, 1.3) * max(width, height)
        camera = pycolmap.Camera.create_from_model_name(index + 1, "SIMPLE_RADIAL", focal, width, height)
        camera.params = [focal, width / 2 + rng.uniform(-4, 4), height / 2 + rng.uniform(-4, 4), rng.uniform(-0.05, 0.05)]
        views.append((camera, np.c_[rotation, -rotation @ center]))
    return views


def write_corner_photos(folder: Path):
    """The photos (gray, some as RGB, some JPEG; one behind a masked occluder) and masks/ in
    `folder`; returns {name: true cam_from_world [3, 4]} and the occluder box (x0, y0, x1, y1)."""
    rng = np.random.default_rng(0)
    textures = [plane_texture(rng) for _ in range(3)]
    truth = {}
    for name, (camera, cam_from_world) in zip(NAMES, corner_views(rng)):
        photo = render(camera, cam_from_world, textures)
        photo = np.clip(photo * rng.uniform(0.8, 1.2) + rng.normal(0, 3, photo.shape), 0, 255).astype(np.uint8)
        if name == MASKED:
            box = (camera.width * 2 // 5, camera.height // 3, camera.width * 2 // 3, camera.height * 4 // 5)
            photo[box[1]:box[3], box[0]:box[2]] = rng.integers(0, 2, (box[3] - box[1], box[2] - box[0])) * 255  # a textured passer-by
            keep = np.ones(photo.shape, dtype=bool)
            keep[box[1]:box[3], box[0]:box[2]] = False
            write_image(folder / "masks" / f"{name}.png", keep)
        write_image(folder / name, np.repeat(photo[..., None], 3, axis=2) if name.endswith(".jpg") else photo)
        truth[name] = cam_from_world
    write_image(folder / "masks" / "lost photo.jpg.png", np.ones((10, 10), dtype=bool))  # a mask of no photo
    return truth, box


def process_data(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cpast_dataparser.process_data.command", "images", *map(str, args), *FLAGS],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    """The photo folder (a space and an accent in its path), the true poses, the occluder box,
    the workspace and the finished process."""
    root = tmp_path_factory.mktemp("process data")
    photos = root / "photos d'archive é"
    truth, box = write_corner_photos(photos)
    workspace = root / "théâtre workspace"
    result = process_data("--data", photos, "--output-dir", workspace)
    assert result.returncode == 0, result.stderr
    return photos, truth, box, workspace, result


def files_under(*folders: Path):
    """{path: content} of the files under the folders."""
    return {path: path.read_bytes() for folder in folders for path in sorted(folder.rglob("*")) if path.is_file()}


def centers(cam_from_worlds) -> np.ndarray:  # [n, 3]
    return np.array([-pose[:, :3].T @ pose[:, 3] for pose in cam_from_worlds])


def similarity(estimated, true):
    """(scale, rotation [3, 3], translation [3]) with true world ~ scale * rotation @ estimated
    world + translation: the rotation that best aligns the camera orientations (R_true ~
    R_estimated @ rotation.T), then scale and translation by least squares on the centers."""
    u, _, vt = np.linalg.svd(sum(t[:, :3].T @ e[:, :3] for e, t in zip(estimated, true)))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    source, target = centers(estimated) @ rotation.T, centers(true)
    source_offsets, target_offsets = source - source.mean(axis=0), target - target.mean(axis=0)
    scale = np.sum(source_offsets * target_offsets) / np.sum(source_offsets ** 2)
    return scale, rotation, target.mean(axis=0) - scale * source.mean(axis=0)


def rotation_angle_degrees(rotation: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(rotation) - 1) / 2, -1.0, 1.0))))


def test_poses_match_the_true_ones_up_to_a_similarity(processed):
    _, truth, _, workspace, _ = processed
    reconstruction = pycolmap.Reconstruction(str(workspace / "sparse" / "0"))
    estimated = {reconstruction.images[i].name: reconstruction.images[i].cam_from_world().matrix() for i in reconstruction.reg_image_ids()}
    assert sorted(estimated) == sorted(NAMES)
    names = sorted(NAMES)
    scale, rotation, translation = similarity([estimated[n] for n in names], [truth[n] for n in names])
    errors = [rotation_angle_degrees(truth[n][:, :3].T @ estimated[n][:, :3] @ rotation.T) for n in names]
    assert max(errors) < 2.0, errors
    aligned = scale * centers([estimated[n] for n in names]) @ rotation.T + translation  # [n, 3] true world
    assert np.linalg.norm(aligned - centers([truth[n] for n in names]), axis=1).max() < 0.03 * SIDE


def test_masked_pixels_give_no_features(processed):
    photos, _, box, workspace, _ = processed
    database = pycolmap.Database.open(str(workspace / "database.db"))
    try:
        image = next(image for image in database.read_all_images() if image.name == MASKED)
        keypoints = database.read_keypoints(image.image_id)[:, :2]  # [K, 2] pixels of the photo as stored
    finally:
        database.close()
    inside = np.all((keypoints >= box[:2]) & (keypoints < box[2:]), axis=1)
    assert len(keypoints) > 300 and not inside.any()
    assert np.array_equal(read_mask(workspace / "masks" / f"{MASKED}.png"), read_mask(photos / "masks" / f"{MASKED}.png"))


def test_workspace_holds_what_the_dataparser_reads(processed):
    photos, _, _, workspace, result = processed
    for name in NAMES:
        assert (workspace / "images" / name).read_bytes() == (photos / name).read_bytes()
    entries = {path.name for path in workspace.iterdir()}
    assert {"database.db", "images", "masks", "sparse"} <= entries and not any(name.startswith(".") for name in entries)
    assert "lost photo.jpg.png" in result.stderr and "ignored" in result.stderr  # the mask of no photo
    outputs = ColmapDataParserConfig(data=workspace).setup().get_dataparser_outputs("train")
    assert sorted(path.relative_to(workspace / "images").as_posix() for path in outputs.image_filenames) == sorted(NAMES)
    assert [path.name for path in outputs.mask_filenames if path is not None] == [f"{MASKED}.png"]


@pytest.mark.skipif(pycolmap.has_cuda, reason="this pycolmap runs dense stereo")
def test_without_cuda_it_says_how_to_get_dense_points(processed):
    _, _, _, workspace, result = processed
    assert not (workspace / "dense").exists()
    assert "no dense points written: this pycolmap has no CUDA" in result.stdout
    assert "--pipeline.model.geometry-loss sparse" in result.stdout


@pytest.mark.skipif(pycolmap.has_cuda, reason="this pycolmap runs dense stereo")
def test_without_cuda_dense_stereo_stops_at_the_gpu_step(processed, tmp_path):
    """The dense path's pycolmap calls as far as a CPU build goes: the undistorted workspace is
    written, then PatchMatch stereo (GPU) refuses."""
    copy = Path(shutil.copytree(processed[3], tmp_path / "copy"))
    with pytest.raises(ValueError, match="CUDA"):
        dense.dense_points(copy, max_image_size=200)
    undistorted = pycolmap.Reconstruction(str(copy / "dense" / "sparse"))
    assert {camera.model.name for camera in undistorted.cameras.values()} == {"PINHOLE"}
    assert sorted(undistorted.images[i].name for i in undistorted.reg_image_ids()) == sorted(NAMES)
    assert all((copy / "dense" / "images" / name).is_file() for name in NAMES)


@pytest.mark.skipif(not pycolmap.has_cuda, reason="dense stereo needs a pycolmap built with CUDA")
def test_with_cuda_dense_points_are_what_the_dataparser_reads(processed):
    workspace = processed[3]
    outputs = ColmapDataParserConfig(data=workspace).setup().get_dataparser_outputs("train")
    assert len(outputs.metadata[MetadataKey.DENSE_POINTS].positions) > 1000


def test_a_second_run_keeps_the_model_unless_overwrite(processed, capsys, monkeypatch):
    photos, _, _, workspace, _ = processed
    model = (workspace / "sparse" / "0" / "images.bin").read_bytes()
    monkeypatch.setattr(sys, "argv", ["ns-process-data", "images", "--data", str(photos), "--output-dir", str(workspace)])
    with pytest.raises(SystemExit) as exit_info:
        command.entrypoint()
    assert exit_info.value.code == 2
    errors = [line for line in capsys.readouterr().err.splitlines() if not line.startswith("warning: ")]
    assert errors == [
        f"error: {workspace / 'database.db'}: already there from an earlier run; pass --overwrite to replace it, or "
        "choose another --output-dir."
    ]
    assert (workspace / "sparse" / "0" / "images.bin").read_bytes() == model


def test_overwrite_in_place_replaces_the_model_and_keeps_the_photos(processed, tmp_path):
    _, _, _, workspace, _ = processed
    copy = Path(shutil.copytree(workspace, tmp_path / "copy"))
    kept = sorted(NAMES)[:5]  # neighbouring views, the masked one among them: a faster run
    for name in sorted(NAMES)[5:]:
        (copy / "images" / name).unlink()
    (copy / "sparse" / "1").mkdir()  # a second model of another run: replaced too
    (copy / "sparse" / "1" / "cameras.bin").write_bytes(b"old")
    photos_before = files_under(copy / "images", copy / "masks")
    result = process_data("--data", copy, "--output-dir", copy, "--overwrite")
    assert result.returncode == 0, result.stderr
    assert sorted(path.name for path in (copy / "sparse").iterdir()) == ["0"]
    reconstruction = pycolmap.Reconstruction(str(copy / "sparse" / "0"))
    assert sorted(reconstruction.images[i].name for i in reconstruction.reg_image_ids()) == kept
    assert files_under(copy / "images", copy / "masks") == photos_before
