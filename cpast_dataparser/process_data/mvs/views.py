"""The photos of an undistorted workspace as stereo sees them: pinhole intrinsics, pose, the
photo in gray and the pixels that may get a depth (not under a mask)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np
import torch

from cpast_studio.data.image_io import read_image, read_mask

LUMINANCE_WEIGHTS = np.array([0.299, 0.587, 0.114])
"""Rec. 601 luma: archival photos are compared in gray, whatever their toning."""


@dataclass
class StereoView:
    """One undistorted photo: COLMAP PINHOLE camera and pose."""

    name: str
    width: int
    height: int
    intrinsics: np.ndarray  # [3, 3], float64: fx, fy, cx, cy (pixel centers at +0.5)
    cam_from_world: np.ndarray  # [3, 4], float64

    @property
    def center(self) -> np.ndarray:  # [3], world frame
        return -self.cam_from_world[:, :3].T @ self.cam_from_world[:, 3]


@dataclass
class ViewImage:
    """A view's pixels on the stereo device."""

    view: StereoView
    gray: torch.Tensor  # [H, W], float32 in [0, 1]
    valid: torch.Tensor  # [H, W], bool: not masked out


def read_views(reconstruction) -> List[StereoView]:
    """The registered images of an undistorted pycolmap.Reconstruction (PINHOLE cameras), in
    image_id order: the order of fused.ply.vis's image indices."""
    views = []
    for image_id in sorted(reconstruction.reg_image_ids()):
        image = reconstruction.images[image_id]
        camera = reconstruction.cameras[image.camera_id]
        fx, fy, cx, cy = camera.params
        intrinsics = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
        pose = np.asarray(image.cam_from_world().matrix(), dtype=np.float64)
        views.append(StereoView(image.name, int(camera.width), int(camera.height), intrinsics, pose))
    return views


def load_view_image(view: StereoView, dense: Path, device: torch.device) -> ViewImage:
    """The view's undistorted photo (dense/images) in gray and its mask (dense/masks), if any."""
    pixels = read_image(dense / "images" / view.name, apply_exif_orientation=False).astype(np.float32) / 255.0
    gray = pixels if pixels.ndim == 2 else pixels[..., :3] @ LUMINANCE_WEIGHTS.astype(np.float32)
    mask_path: Optional[Path] = dense / "masks" / f"{view.name}.png"
    valid = read_mask(mask_path) if mask_path.is_file() else np.ones(gray.shape, dtype=bool)
    return ViewImage(view, torch.as_tensor(gray, device=device), torch.as_tensor(valid, device=device))


def half_size(image: ViewImage) -> ViewImage:
    """The photo at half its size (2 x 2 pixel means; a pixel is valid where all four are) with
    its intrinsics halved: a pixel center x maps to x / 2 with COLMAP's +0.5 centers."""
    import torch.nn.functional as F

    view = image.view
    gray = F.avg_pool2d(image.gray[None, None], 2)[0, 0]
    valid = -F.max_pool2d(-image.valid.float()[None, None], 2)[0, 0] > 0.5
    intrinsics = np.diag([0.5, 0.5, 1.0]) @ view.intrinsics
    half = StereoView(view.name, gray.shape[1], gray.shape[0], intrinsics, view.cam_from_world)
    return ViewImage(half, gray, valid)
