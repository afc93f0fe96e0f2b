"""COLMAP's undistorted workspace: `dense/images/` and `dense/sparse/` (PINHOLE cameras, at most
max_image_size pixels on the longest side) written by pycolmap's image undistorter, which runs on
the CPU, plus the masks undistorted alike into `dense/masks/<image name>.png` (0 = ignore)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import cv2
import numpy as np

from cpast_dataparser.dataset_files import mask_file
from cpast_studio.data.image_io import read_mask, write_image
from cpast_studio.utils.pycolmap_import import pycolmap


def undistort_workspace(model_folder: Path, images_folder: Path, masks_folder: Optional[Path], dense: Path,
                        max_image_size: int) -> None:
    """dense/images, dense/sparse, dense/stereo (COLMAP's layout) and dense/masks."""
    options = pycolmap.UndistortCameraOptions()
    options.max_image_size = max_image_size
    pycolmap.undistort_images(str(dense), str(model_folder), str(images_folder), output_type="COLMAP",
                              undistort_options=options)
    if masks_folder is None or not masks_folder.is_dir():
        return
    distorted = pycolmap.Reconstruction(str(model_folder))
    undistorted = pycolmap.Reconstruction(str(dense / "sparse"))
    for image_id in undistorted.reg_image_ids():
        image = undistorted.images[image_id]
        source = mask_file(masks_folder, image.name)
        if source is not None:
            original_camera = distorted.cameras[distorted.images[image_id].camera_id]
            keep = undistort_mask(read_mask(source), original_camera, undistorted.cameras[image.camera_id])
            write_image(dense / "masks" / f"{image.name}.png", keep)


def undistort_mask(keep: np.ndarray, original_camera, undistorted_camera) -> np.ndarray:
    """bool [h, w] of the undistorted camera: the mask's pixel (nearest) under each pixel's ray;
    pixels whose ray leaves the original photo are not kept."""
    width, height = undistorted_camera.width, undistorted_camera.height
    columns, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)  # pixel centers, COLMAP's
    rays = undistorted_camera.cam_from_img(np.stack([columns.ravel(), rows.ravel()], axis=1))  # [h * w, 2]
    original = original_camera.img_from_cam(np.c_[rays, np.ones(len(rays))])  # [h * w, 2]
    scale = np.array([keep.shape[1] / original_camera.width, keep.shape[0] / original_camera.height])
    maps = (original * scale - 0.5).astype(np.float32).reshape(height, width, 2)
    remapped = cv2.remap(keep.astype(np.uint8), maps[..., 0], maps[..., 1], cv2.INTER_NEAREST,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return remapped > 0
