"""ns-process-data images on rendered photos of a textured corner (floor and two walls): the
poses it recovers match the true ones up to a similarity, masks are honored, the workspace is
what the dataparser reads, and ns-train meshes the corner from it (the whole photos route).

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
import trimesh

from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_dataparser.process_data import command, dense
from cpast_dataparser.process_data.mvs.dense_stereo import DenseStereoConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_io import read_mask
from short_run import train_shrunk
from textured_corner import MASKED, NAMES, SIDE, write_corner_photos

pytestmark = pytest.mark.slow  # runs COLMAP's SfM on a scene: not in the fast subset (docs/dependencies.md)

FLAGS = ("--max-image-size", "400", "--max-num-features", "2000", "--dense.max-image-size", "64")  # small and fast


def process_data(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cpast_dataparser.process_data.command", "images", *map(str, args), *FLAGS],
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def processed(tmp_path_factory):
    """The photo folder (a space and an accent in its path), the true poses, the occluder box,
    the workspace and the finished process."""
    root = tmp_path_factory.mktemp("process data")
    photos = root / "photos d'archive é"
    views, box = write_corner_photos(photos)
    truth = {name: pose for name, (_, pose) in views.items()}
    workspace = root / "théâtre workspace"
    result = process_data("--data", photos, "--output-dir", workspace)
    assert result.returncode == 0, result.stderr
    return photos, truth, box, workspace, result


def files_under(*folders: Path):
    """{path: content} of the files under the folders."""
    return {path: path.read_bytes() for folder in folders for path in sorted(folder.rglob("*")) if path.is_file()}


def posed_cameras(workspace: Path) -> dict:
    """{name: cam_from_world [3, 4]} of the photos the workspace's model posed."""
    reconstruction = pycolmap.Reconstruction(str(workspace / "sparse" / "0"))
    return {reconstruction.images[i].name: reconstruction.images[i].cam_from_world().matrix() for i in reconstruction.reg_image_ids()}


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
    estimated = posed_cameras(workspace)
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


def test_dense_points_follow_the_poses_and_are_what_the_dataparser_reads(processed):
    workspace, result = processed[3], processed[4]
    assert "dense points in" in result.stdout and "--pipeline.model.geometry-loss sparse" not in result.stdout
    outputs = ColmapDataParserConfig(data=workspace).setup().get_dataparser_outputs("train")
    assert len(outputs.metadata[MetadataKey.DENSE_POINTS].positions) > 500


@pytest.mark.skipif(pycolmap.has_cuda, reason="this pycolmap runs COLMAP's dense stereo")
def test_without_cuda_colmaps_stereo_stops_at_the_gpu_step(processed, tmp_path):
    """COLMAP's dense route as far as a CPU build goes: the undistorted workspace is written,
    then PatchMatch stereo (GPU) refuses (ns-process-data takes the torch stereo instead)."""
    workspace, dense_folder = processed[3], tmp_path / "dense"
    with pytest.raises(ValueError, match="CUDA"):
        dense.colmap_dense_points(workspace / "sparse" / "0", workspace / "images", workspace / "masks", dense_folder,
                                  DenseStereoConfig(max_image_size=64))
    undistorted = pycolmap.Reconstruction(str(dense_folder / "sparse"))
    assert {camera.model.name for camera in undistorted.cameras.values()} == {"PINHOLE"}
    assert sorted(undistorted.images[i].name for i in undistorted.reg_image_ids()) == sorted(NAMES)
    assert all((dense_folder / "images" / name).is_file() for name in NAMES)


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


def distance_to_corner(points: np.ndarray) -> np.ndarray:
    """[n]: distance of points [n, 3] (true world) to the floor and walls, each [0, SIDE]^2."""
    distances = []
    for axis in range(3):
        in_plane = np.clip(points, 0, SIDE)
        in_plane[:, axis] = 0.0
        distances.append(np.linalg.norm(points - in_plane, axis=1))
    return np.min(distances, axis=0)


def test_the_whole_route_photos_to_workspace_to_mesh(processed, tmp_path):
    """Photos only -> ns-process-data images -> ns-train cpast-fast (shrunk, 300 steps) on its
    workspace: the mesh it writes, in the SfM model's frame, lies on the corner once the poses'
    similarity maps it into the true frame, and covers the floor and both walls. Measured: median
    distance 1.7% of the side (the mesh's cells are 2.5%), a tenth of the vertices 11% or more
    away (the sky's edge)."""
    _, truth, _, workspace, _ = processed
    run = train_shrunk(workspace, tmp_path / "runs", "corner", steps=300, mesh_resolution=64)
    estimated = posed_cameras(workspace)
    names = sorted(NAMES)
    scale, rotation, translation = similarity([estimated[n] for n in names], [truth[n] for n in names])
    vertices = np.asarray(trimesh.load(run / "mesh.ply", process=False).vertices)
    in_true_world = scale * vertices @ rotation.T + translation  # [n, 3]
    distances = distance_to_corner(in_true_world)
    assert np.median(distances) < 0.03 * SIDE
    near = in_true_world[distances < 0.03 * SIDE]
    for axis in range(3):  # the floor and both walls are in the mesh
        assert (np.abs(near[:, axis]) < 0.03 * SIDE).sum() > 0.1 * len(near), axis
