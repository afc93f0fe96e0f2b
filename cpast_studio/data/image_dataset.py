"""Loads a split's photos as the cameras see them: resized, undistorted, masked, gray as luminance."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np
import torch
from torch import Tensor

from cpast_studio.cameras.cameras import Cameras, undistort_image
from cpast_studio.data import load_cache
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


def load_split_images(outputs: DataparserOutputs, description: str, cache: Optional[Path] = None) -> List[LoadedImage]:
    """The split's photos, loaded in parallel (decoding, resizing and undistorting release the
    GIL); with a cache folder, each photo is read back from it when its files and camera are
    unchanged, and written there otherwise (load_cache.py). Says how many pixels its masks take out."""
    is_gray = outputs.metadata.get(MetadataKey.IS_GRAY)
    masks = outputs.mask_filenames or [None] * len(outputs.image_filenames)

    def load(index: int) -> LoadedImage:
        gray = bool(is_gray[index]) if is_gray is not None else False
        arguments = (outputs.image_filenames[index], masks[index], outputs.cameras, index, gray, outputs.mask_ignored_labels)
        return load_image(*arguments) if cache is None else _cached_image(cache, *arguments)

    with ThreadPoolExecutor(max_workers=os.cpu_count()) as pool:
        loaded = pool.map(load, range(len(outputs.image_filenames)))
        bar = progress_bar(loaded, f"{description} ({'cached, ' if cache else ''}resize, undistort)", total=len(outputs.image_filenames), unit="photo")
        images = list(bar)
    masked = sum(image.num_masked for image in images)
    if any(mask is not None for mask in masks):
        total = sum(image.valid.size for image in images)
        print(f"{description}: masks take out {masked} of {total} pixels ({100 * masked / total:.2f}%), "
              f"in {sum(image.num_masked > 0 for image in images)} of {len(images)} photos")
    return images


def _cached_image(cache: Path, image_path: Path, mask_path: Optional[Path], cameras: Cameras, index: int, is_gray: bool,
                  ignored_labels: Sequence[int]) -> LoadedImage:
    camera = [int(cameras.width[index]), int(cameras.height[index]), cameras.intrinsics_matrix(index).tolist(),
              cameras.distortion_params[index].tolist()]
    stamps = load_cache.file_stamp(image_path), load_cache.file_stamp(mask_path)
    key = load_cache.cache_key(*stamps, camera, is_gray, list(ignored_labels))
    path = cache / "photos" / f"{load_cache.cache_key(str(Path(image_path).resolve()), camera[:2])}.npz"  # the photo at its size
    stored = load_cache.read_entry(path, key)
    if stored is not None and stored["rgb"].shape == (camera[1], camera[0], 3):
        return LoadedImage(rgb=stored["rgb"], valid=stored["valid"], num_masked=int(stored["num_masked"]))
    image = load_image(image_path, mask_path, cameras, index, is_gray, ignored_labels)
    load_cache.write_entry(path, key, rgb=image.rgb, valid=image.valid, num_masked=np.array(image.num_masked))
    return image


@dataclass
class PixelTable:
    """Every usable pixel of a split, flattened so a batch is one random gather: 7 bytes a
    pixel (color, and where it is in its photo); the photo of a row comes from `offsets`."""

    rgb: Tensor  # uint8 [num_pixels, 3]
    pixel: Tensor  # int32 [num_pixels]: y * width + x in its photo
    offsets: Tensor  # long [num_images + 1]: photo i's pixels are rows offsets[i]:offsets[i + 1]
    widths: Tensor  # long [num_images]

    def __len__(self) -> int:
        return self.rgb.shape[0]

    def image_index(self, rows: Tensor) -> Tensor:  # [n] -> long [n]
        return torch.searchsorted(self.offsets, rows, right=True) - 1

    def xy(self, rows: Tensor, image_index: Tensor) -> Tensor:  # [n], [n] -> float32 [n, 2], pixel centers
        pixel, width = self.pixel[rows].long(), self.widths[image_index]
        return torch.stack([pixel % width, pixel // width], dim=-1).float() + 0.5

    @staticmethod
    def from_images(images: List[LoadedImage], image_filenames: List[Path]) -> "PixelTable":
        counts = [int(image.valid.sum()) for image in images]
        if sum(counts) == 0:
            raise CpastUserError(f"{image_filenames[0].parent}: every pixel is masked out; nothing to train on")
        offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
        rgb = np.empty((offsets[-1], 3), dtype=np.uint8)
        pixel = np.empty(offsets[-1], dtype=np.int32)
        bar = progress_bar(enumerate(images), f"Pixel table ({int(offsets[-1]):,} pixels)", total=len(images), unit="photo")
        for index, image in bar:  # filled in place: no per-photo copies to concatenate
            valid = image.valid.reshape(-1)
            rows = slice(offsets[index], offsets[index + 1])
            if counts[index] == valid.size:  # no pixel masked out: plain copies
                rgb[rows] = image.rgb.reshape(-1, 3)
                pixel[rows] = np.arange(valid.size, dtype=np.int32)
            else:
                rgb[rows] = image.rgb.reshape(-1, 3)[valid]
                pixel[rows] = np.flatnonzero(valid)
        return PixelTable(
            rgb=torch.from_numpy(rgb),
            pixel=torch.from_numpy(pixel),
            offsets=torch.from_numpy(offsets),
            widths=torch.tensor([image.valid.shape[1] for image in images], dtype=torch.long),
        )
