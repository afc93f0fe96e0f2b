"""The photos to pose and their masks: found, named as COLMAP names them, and checked."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Tuple

import cv2
import numpy as np

from cpast_dataparser.colmap_model import PHOTO_SUFFIXES
from cpast_dataparser.dataset_files import mask_file, unused_masks
from cpast_studio.data.image_io import read_image, read_image_size
from cpast_studio.utils.errors import CpastUserError


@dataclass
class Photo:
    """A photo to pose."""

    name: str  # path relative to the photo folder with "/" separators: COLMAP's image name
    path: Path
    size: Tuple[int, int]  # (width, height) as stored (EXIF orientation ignored, like COLMAP)
    mask: Optional[Path]  # 0 = ignore; the photo's size


def read_gray(photo: Photo) -> np.ndarray:
    """The photo's pixels as stored (EXIF orientation ignored, as COLMAP reads them and its
    keypoints refer to), in gray: [H, W]."""
    image = read_image(photo.path, apply_exif_orientation=False)
    return image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)


def photo_folder(data: Path) -> Path:
    """`data` itself, or `data/images` when `data` is a COLMAP workspace (it has images/)."""
    if not data.exists():
        raise CpastUserError(f"{data}: photo folder not found.")
    if not data.is_dir():
        raise CpastUserError(f"{data}: not a folder (give the folder that holds the photos).")
    images = data / "images"
    return images if images.is_dir() else data


def default_masks_folder(photos_folder: Path) -> Optional[Path]:
    """masks/ inside the photo folder, else beside it when the photo folder is a workspace's
    images/ (COLMAP's layout); None when neither exists."""
    candidates = [photos_folder / "masks"] + ([photos_folder.parent / "masks"] if photos_folder.name == "images" else [])
    return next((folder for folder in candidates if folder.is_dir()), None)


def find_photos(folder: Path, masks_folder: Optional[Path]) -> List[Photo]:
    """The photos under `folder` (subfolders included, hidden files and the masks folder left
    out), sorted by name, each with its mask from `masks_folder` if there is one."""
    excluded = masks_folder.resolve() if masks_folder is not None else None
    paths = sorted(path for path in folder.rglob("*") if _is_photo(path, folder, excluded))
    if len(paths) < 2:
        found = "no photos" if not paths else f"only one photo ({paths[0].name})"
        suffixes = ", ".join(sorted(PHOTO_SUFFIXES))
        raise CpastUserError(f"{folder}: {found} here ({suffixes}; subfolders included); posing needs at least 2 overlapping photos.")
    photos = [Photo(path.relative_to(folder).as_posix(), path, read_image_size(path), None) for path in paths]
    if masks_folder is not None:
        _attach_masks(photos, masks_folder, folder)
    return photos


def _is_photo(path: Path, folder: Path, excluded: Optional[Path]) -> bool:
    if path.suffix.lower() not in PHOTO_SUFFIXES or any(part.startswith(".") for part in path.relative_to(folder).parts):
        return False
    return path.is_file() and not (excluded is not None and path.resolve().is_relative_to(excluded))


def _attach_masks(photos: List[Photo], masks_folder: Path, folder: Path) -> None:
    """Each photo's `<name>.png` or `<stem>.png` mask, which must have the photo's size (COLMAP
    drops features by the mask pixel at their position); masks of no photo are warned about."""
    if not masks_folder.is_dir():
        raise CpastUserError(f"{masks_folder}: masks folder not found.")
    for photo in photos:
        photo.mask = mask_file(masks_folder, photo.name)
        if photo.mask is None:
            continue
        width, height = read_image_size(photo.mask)
        if (width, height) != photo.size:
            raise CpastUserError(
                f"{photo.mask}: mask is {width}x{height} pixels but its photo {photo.path} is "
                f"{photo.size[0]}x{photo.size[1]}; a mask must have its photo's size."
            )
    unused = unused_masks(masks_folder, [photo.mask for photo in photos if photo.mask is not None])
    if unused:
        print(f"warning: {masks_folder}: {len(unused)} mask(s) for no photo in {folder}, ignored "
              f"(e.g. {unused[0].name})", file=sys.stderr)
