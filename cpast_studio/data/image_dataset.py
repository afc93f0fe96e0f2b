"""Loads a split's photos as the cameras see them: resized, undistorted, masked, gray as luminance."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from cpast_studio.cameras.cameras import Cameras, undistort_image
from cpast_studio.data.dataparsers.base_dataparser import DataparserOutputs, MetadataKey
from cpast_studio.data.image_io import read_image, read_mask, resize_image
from cpast_studio.utils.colors import LUMINANCE_WEIGHTS
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.progress import progress_bar



@dataclass
class LoadedImage:
    rgb: np.ndarray  # uint8 [height, width, 3]; a gray photo holds its luminance in all channels
    valid: np.ndarray  # bool [height, width]: not masked out and inside the undistorted image
    num_masked: int = 0  # pixels its mask takes out (at the camera's size, before undistortion)


def _as_rgb(image: np.ndarray, is_gray: bool) -> np.ndarray:  # -> uint8 [h, w, 3]
    if image.ndim == 2:
        image = image[..., None]
    if image.shape[-1] == 1:
        return np.repeat(image, 3, axis=-1)
    if is_gray:  # a toned print (sepia, cyanotype): its tint is not scene color
        gray = np.clip(np.rint(image.astype(np.float64) @ np.asarray(LUMINANCE_WEIGHTS)), 0, 255).astype(np.uint8)
        return np.repeat(gray[..., None], 3, axis=-1)
    return image


def load_image(
    image_path: Path, mask_path: Optional[Path], cameras: Cameras, index: int, is_gray: bool,
    ignored_labels: Sequence[int] = (),
) -> LoadedImage:
    """The photo at the camera's (possibly reduced) size with distortion removed; `ignored_labels`
    are masked where the mask is a label map."""
    width, height = int(cameras.width[index]), int(cameras.height[index])
    # Pixels as stored, as COLMAP reads them (it ignores EXIF orientation).
    rgb = resize_image(_as_rgb(read_image(image_path, apply_exif_orientation=False), is_gray), width, height)
    valid = np.ones((height, width), dtype=np.uint8)
    if mask_path is not None:
        mask = read_mask(mask_path, ignored_labels=ignored_labels)
        valid = resize_image(mask.astype(np.uint8), width, height, nearest=True)
    num_masked = int(valid.size - np.count_nonzero(valid))
    intrinsics = cameras.intrinsics_matrix(index)
    distortion = cameras.distortion_params[index].numpy()
    rgb = undistort_image(rgb, intrinsics, distortion)
    valid = undistort_image(valid, intrinsics, distortion, nearest=True)
    return LoadedImage(rgb=rgb, valid=valid.astype(bool), num_masked=num_masked)


def load_split_images(outputs: DataparserOutputs, description: str) -> List[LoadedImage]:
    """The split's photos; says how many pixels its masks take out."""
    is_gray = outputs.metadata.get(MetadataKey.IS_GRAY)
    masks = outputs.mask_filenames or [None] * len(outputs.image_filenames)
    images = []
    for index in progress_bar(range(len(outputs.image_filenames)), description):
        gray = bool(is_gray[index]) if is_gray is not None else False
        images.append(load_image(outputs.image_filenames[index], masks[index], outputs.cameras, index, gray, outputs.mask_ignored_labels))
    masked = sum(image.num_masked for image in images)
    if any(mask is not None for mask in masks):
        total = sum(image.valid.size for image in images)
        print(f"{description}: masks take out {masked} of {total} pixels ({100 * masked / total:.2f}%), "
              f"in {sum(image.num_masked > 0 for image in images)} of {len(images)} photos")
    return images


@dataclass
class PixelTable:
    """Every usable pixel of a split, flattened so a batch is one random gather."""

    rgb: Tensor  # uint8 [num_pixels, 3]
    xy: Tensor  # float32 [num_pixels, 2], pixel centers (x + 0.5, y + 0.5)
    image_index: Tensor  # long [num_pixels]

    def __len__(self) -> int:
        return self.rgb.shape[0]

    @staticmethod
    def from_images(images: List[LoadedImage], image_filenames: List[Path]) -> "PixelTable":
        rgbs, xys, indices = [], [], []
        for index, image in enumerate(images):
            ys, xs = np.nonzero(image.valid)
            rgbs.append(image.rgb[ys, xs])
            xys.append(np.stack([xs, ys], axis=-1).astype(np.float32) + 0.5)
            indices.append(np.full(len(xs), index, dtype=np.int64))
        if sum(len(x) for x in xys) == 0:
            raise CpastUserError(f"{image_filenames[0].parent}: every pixel is masked out; nothing to train on")
        return PixelTable(
            rgb=torch.from_numpy(np.concatenate(rgbs)),
            xy=torch.from_numpy(np.concatenate(xys)),
            image_index=torch.from_numpy(np.concatenate(indices)),
        )
