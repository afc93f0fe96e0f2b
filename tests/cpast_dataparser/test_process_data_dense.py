"""ns-process-data dense on rendered photos of a textured corner with their true poses: the
depth and normal maps are close to the truth, fused.ply and fused.ply.vis are COLMAP's formats
in the image order of dense/sparse and read by the dataparser, masked pixels get no depth,
and an earlier run's dense/ is kept unless --overwrite."""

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
from cpast_dataparser.fused_points import read_fused_ply, read_visibility
from cpast_dataparser.process_data.mvs.colmap_arrays import read_array
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_io import read_mask
from textured_corner import MASKED, SIDE, true_depth, write_corner_photos, write_true_model

pytestmark = pytest.mark.slow  # runs ns-process-data dense on a scene: not in the fast subset

MAX_IMAGE_SIZE = 96
"""Small photos, and 6 of the corner's 10: stereo takes seconds."""
NUM_VIEWS = 6
COLMAP_PLY_HEADER = ("ply\nformat binary_little_endian 1.0\nelement vertex {}\nproperty float x\nproperty float y\n"
                     "property float z\nproperty float nx\nproperty float ny\nproperty float nz\nproperty uchar red\n"
                     "property uchar green\nproperty uchar blue\nend_header\n")


def dense_command(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "cpast_dataparser.process_data.command", "dense", *map(str, args)],
                          capture_output=True, text=True, timeout=600)


@pytest.fixture(scope="module")
def corner(tmp_path_factory):
    """A workspace (images/, masks/, sparse/0 with the true poses), its views and dense/ written
    into it by ns-process-data dense."""
    workspace = tmp_path_factory.mktemp("dense corner") / "atelier é"
    views, _ = write_corner_photos(workspace / "images")
    shutil.move(str(workspace / "images" / "masks"), str(workspace / "masks"))
    (workspace / "masks" / "lost photo.jpg.png").unlink()
    views = dict(list(views.items())[:NUM_VIEWS])  # the masked photo among them
    write_true_model(workspace / "sparse" / "0", views)
    result = dense_command("--data", workspace, "--max-image-size", MAX_IMAGE_SIZE)
    assert result.returncode == 0, result.stderr
    return workspace, views, result


def undistorted_views(dense: Path):
    """[(name, pycolmap.Camera, cam_from_world [3, 4])] of dense/sparse in image_id order."""
    reconstruction = pycolmap.Reconstruction(str(dense / "sparse"))
    images = [reconstruction.images[i] for i in sorted(reconstruction.reg_image_ids())]
    return [(image.name, reconstruction.cameras[image.camera_id], np.asarray(image.cam_from_world().matrix())) for image in images]


def test_depth_maps_are_close_to_the_truth(corner):
    workspace = corner[0]
    errors, kept, sky_depths = [], [], 0
    for name, camera, pose in undistorted_views(workspace / "dense"):
        depth = read_array(workspace / "dense" / "stereo" / "depth_maps" / f"{name}.geometric.bin")
        assert depth.shape == (camera.height, camera.width)
        truth = true_depth(camera, pose)  # inf on the sky
        has_depth = depth > 0
        sky = ~np.isfinite(truth[has_depth])
        sky_depths += sky.sum()
        errors.append(np.where(sky, np.inf, np.abs(depth[has_depth] - truth[has_depth]) / np.where(sky, 1.0, truth[has_depth])))
        kept.append(has_depth[np.isfinite(truth)].mean())
    errors = np.concatenate(errors)
    assert np.mean(errors < 0.01) > 0.95, np.percentile(errors, [50, 90])  # 0.94 without the plane-support filter
    assert np.median(kept) > 0.5, kept
    assert sky_depths <= 5  # 39 without the plane-support filter: scattered, unsupported by their neighbours


def test_normal_maps_are_the_planes_normals(corner):
    workspace = corner[0]
    cosines = []
    for name, camera, pose in undistorted_views(workspace / "dense"):
        depth = read_array(workspace / "dense" / "stereo" / "depth_maps" / f"{name}.geometric.bin")
        normal = read_array(workspace / "dense" / "stereo" / "normal_maps" / f"{name}.geometric.bin")  # camera frame
        rows, columns = np.nonzero(depth > 0)
        rays = np.c_[camera.cam_from_img(np.c_[columns + 0.5, rows + 0.5]), np.ones(len(rows))]
        world = (rays * depth[rows, columns, None] - pose[:, 3]) @ pose[:, :3]  # [n, 3]
        plane = np.argmin(np.abs(world), axis=1)  # the plane each point lies on: its coordinate nearest 0
        true_normal = np.eye(3)[plane] @ pose[:, :3].T  # into the camera frame; the planes face the cameras (+ side)
        cosines.append(np.sum(normal[rows, columns] * true_normal, axis=1))
    cosines = np.concatenate(cosines)
    assert np.mean(cosines > np.cos(np.radians(15))) > 0.8


def test_fused_points_are_colmaps_files_on_the_surface(corner):
    workspace = corner[0]
    fused = workspace / "dense" / "fused.ply"
    points = read_fused_ply(fused)
    num_points = len(points.positions)
    assert num_points > 2000
    assert fused.read_bytes().startswith(COLMAP_PLY_HEADER.format(num_points).encode())
    assert len(trimesh.load(fused, process=False).vertices) == num_points
    distance_to_planes = np.abs(points.positions).min(axis=1)  # each plane is a coordinate = 0
    assert np.mean(distance_to_planes < 0.01 * SIDE) > 0.95
    inside = np.all((points.positions > -0.01 * SIDE) & (points.positions < 1.01 * SIDE), axis=1)
    assert inside.mean() > 0.97  # a few past the corner's edges: fusion's defaults are loose for 400 px photos (docs/dense.md)


def test_vis_lists_the_photos_that_see_each_point_in_dense_sparse_order(corner):
    workspace = corner[0]
    points = read_fused_ply(workspace / "dense" / "fused.ply")
    views = undistorted_views(workspace / "dense")
    visibility = read_visibility(workspace / "dense" / "fused.ply.vis", len(points.positions), len(views))
    assert np.all(np.bincount(visibility.point_indices, minlength=len(points.positions)) >= 2)
    for index, (name, camera, pose) in enumerate(views):
        listed = visibility.point_indices[visibility.offsets[index]:visibility.offsets[index + 1]]
        local = points.positions[listed] @ pose[:, :3].T + pose[:, 3]
        pixels = camera.img_from_cam(local)
        depth = read_array(workspace / "dense" / "stereo" / "depth_maps" / f"{name}.geometric.bin")
        inside = (pixels >= 0).all(axis=1) & (pixels[:, 0] < camera.width) & (pixels[:, 1] < camera.height)
        assert inside.mean() > 0.97, name  # a fused point is the median of its pixels: some fall just outside
        map_depth = depth[pixels[inside, 1].astype(int), pixels[inside, 0].astype(int)]
        assert np.mean(np.abs(map_depth - local[inside, 2]) < 0.02 * local[inside, 2]) > 0.9, name


def test_masked_pixels_get_no_depth(corner):
    workspace, views, _ = corner
    mask = read_mask(workspace / "dense" / "masks" / f"{MASKED}.png")
    depth = read_array(workspace / "dense" / "stereo" / "depth_maps" / f"{MASKED}.geometric.bin")
    assert mask.shape == depth.shape and 0.05 < 1 - mask.mean() < 0.5
    assert np.all(depth[~mask] == 0)
    assert np.mean(depth[mask] > 0) > 0.3


def test_the_dataparser_reads_the_dense_points(corner):
    workspace = corner[0]
    outputs = ColmapDataParserConfig(data=workspace).setup().get_dataparser_outputs("train")
    dense_points = outputs.metadata[MetadataKey.DENSE_POINTS]
    assert len(dense_points.positions) == len(read_fused_ply(workspace / "dense" / "fused.ply").positions)


def test_it_shows_progress_per_photo_and_writes_previews(corner):
    workspace, views, result = corner
    assert "photometric stereo" in result.stderr and "photo/s" in result.stderr
    assert "undistorters.cc" not in result.stderr and "fusion.cc" not in result.stderr  # COLMAP's log only with --verbose
    previews = sorted((workspace / "dense" / "stereo" / "previews").rglob("*.png"))
    assert len(previews) == len(views)


def test_a_second_run_keeps_dense_unless_overwrite(corner, tmp_path):
    workspace = Path(shutil.copytree(corner[0], tmp_path / "copy"))
    before = (workspace / "dense" / "fused.ply").read_bytes()
    result = dense_command("--data", workspace, "--max-image-size", MAX_IMAGE_SIZE)
    assert result.returncode == 2
    assert result.stderr.strip() == (f"error: {workspace / 'dense'}: already there from an earlier run; pass --overwrite to "
                                     "replace it, or choose another --output-dir.")
    assert (workspace / "dense" / "fused.ply").read_bytes() == before
    result = dense_command("--data", workspace, "--max-image-size", 64, "--overwrite", "--verbose")
    assert result.returncode == 0, result.stderr
    assert "fusion.cc" in result.stderr  # COLMAP's own log
    assert max(read_array(next((workspace / "dense" / "stereo" / "depth_maps").glob("*.geometric.bin"))).shape) <= 64
    assert not any(path.name.startswith(".ns-process-data") for path in workspace.iterdir())


def test_another_output_dir_gets_a_workspace_and_the_source_stays(corner, tmp_path):
    source = corner[0]
    before = sorted(path.relative_to(source) for path in source.rglob("*"))
    output = tmp_path / "copie"
    result = dense_command("--data", source, "--output-dir", output, "--max-image-size", 48)
    assert result.returncode == 0, result.stderr
    assert sorted(path.relative_to(source) for path in source.rglob("*")) == before
    assert (output / "dense" / "fused.ply").is_file() and (output / "sparse" / "0" / "images.bin").is_file()
    assert (output / "masks" / f"{MASKED}.png").is_file()
    assert ColmapDataParserConfig(data=output).setup().get_dataparser_outputs("train").image_filenames


def test_without_a_sparse_model_it_says_so(tmp_path):
    (tmp_path / "images").mkdir()
    result = dense_command("--data", tmp_path)
    assert result.returncode == 2
    assert result.stderr.startswith(f"error: {tmp_path}: no COLMAP sparse model found (looked in {tmp_path / 'sparse/0'}")
    assert len(result.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("flag", ["--max-image-size", "--max-source-images", "--window-radius"])
def test_nonpositive_stereo_flags(tmp_path, flag):
    result = dense_command("--data", tmp_path, flag, 0)
    assert result.returncode == 2
    assert result.stderr.strip() == f"error: {flag} must be positive, got 0."


def test_a_negative_plane_support_is_refused(tmp_path):
    result = dense_command("--data", tmp_path, "--filter-min-plane-support", -1)
    assert result.returncode == 2
    assert result.stderr.strip() == "error: --filter-min-plane-support must be 0 or more, got -1."
