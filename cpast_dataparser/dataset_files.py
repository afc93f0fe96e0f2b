"""The photo and mask file of each model image, checked against the COLMAP camera."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional, Tuple

from cpast_studio.data.image_io import read_image_size
from cpast_studio.utils.errors import CpastUserError

ASPECT_TOLERANCE_PIXELS = 1.0
"""A resized copy of a photo may differ from the exact aspect ratio by rounding to whole pixels."""


def image_file(images_folder: Path, name: str) -> Path:
    """The photo COLMAP calls `name` (a path relative to the images folder)."""
    path = images_folder / name
    if not path.is_file():
        raise CpastUserError(f"{path}: image of the COLMAP model not found in {images_folder}.")
    return path


def mask_file(masks_folder: Path, name: str) -> Optional[Path]:
    """COLMAP's `masks/<name>.png` (e.g. masks/img_003.jpg.png), else `masks/<stem>.png`."""
    for candidate in (masks_folder / f"{name}.png", (masks_folder / name).with_suffix(".png")):
        if candidate.is_file():
            return candidate
    return None


def unused_masks(masks_folder: Path, used: List[Path]) -> List[Path]:
    """Mask files under `masks_folder` that belong to no model image (a photo COLMAP did not
    register, or a typo in the name)."""
    if not masks_folder.is_dir():
        return []
    used_set = {path.resolve() for path in used}
    return sorted(path for path in masks_folder.rglob("*.png") if path.resolve() not in used_set)


def check_size_matches_camera(path: Path, camera_size: Tuple[int, int], what: str = "image") -> Tuple[int, int]:
    """(width, height) of the file as stored; it must be the camera's size or a uniformly
    resized copy of it (EXIF orientation is ignored, like COLMAP does)."""
    width, height = read_image_size(path)
    camera_width, camera_height = camera_size
    if (width, height) == (camera_width, camera_height):
        return width, height
    expected_height = width * camera_height / camera_width
    if abs(height - expected_height) > ASPECT_TOLERANCE_PIXELS * max(1.0, width / camera_width):
        raise CpastUserError(
            f"{path}: {what} is {width}x{height} pixels but its COLMAP camera is {camera_width}x{camera_height} "
            "(different aspect ratio: rotated or cropped after COLMAP ran?)."
        )
    return width, height
