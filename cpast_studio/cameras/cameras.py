"""Pinhole cameras with optional OpenCV distortion, and ray generation.

Conventions: `camera_to_worlds` are OpenCV/COLMAP style (x right, y down, z forward), pixel
centers at +0.5 as in COLMAP. Distortion is removed from images when they are loaded
(`undistort_image`), after which rays are generated with the pinhole model.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
import torch
from torch import Tensor

from cpast_studio.cameras.rays import RayBundle


@dataclass
class Cameras:
    """Per-image intrinsics and poses of a set of cameras."""

    camera_to_worlds: Tensor  # [num_cameras, 3, 4]
    fx: Tensor  # [num_cameras]
    fy: Tensor  # [num_cameras]
    cx: Tensor  # [num_cameras]
    cy: Tensor  # [num_cameras]
    width: Tensor  # [num_cameras], long
    height: Tensor  # [num_cameras], long
    distortion_params: Tensor  # [num_cameras, 4]: OpenCV k1, k2, p1, p2

    def __len__(self) -> int:
        return self.camera_to_worlds.shape[0]

    def __getitem__(self, index) -> "Cameras":
        index = torch.as_tensor(index).reshape(-1)
        return Cameras(**{name: getattr(self, name)[index] for name in self.__dataclass_fields__})

    def to(self, device) -> "Cameras":
        return Cameras(**{name: getattr(self, name).to(device) for name in self.__dataclass_fields__})

    def intrinsics_matrix(self, camera_index: int) -> np.ndarray:  # [3, 3]
        return np.array(
            [
                [float(self.fx[camera_index]), 0.0, float(self.cx[camera_index])],
                [0.0, float(self.fy[camera_index]), float(self.cy[camera_index])],
                [0.0, 0.0, 1.0],
            ]
        )

    def without_distortion(self) -> "Cameras":
        return replace(self, distortion_params=torch.zeros_like(self.distortion_params))

    def rescaled(self, factors: Tensor) -> "Cameras":
        """Cameras for images resized by `factors` [num_cameras] (sizes rounded like cv2.resize)."""
        new_width = torch.clamp(torch.round(self.width * factors), min=1).long()
        new_height = torch.clamp(torch.round(self.height * factors), min=1).long()
        scale_x = new_width / self.width
        scale_y = new_height / self.height
        return replace(
            self,
            fx=self.fx * scale_x,
            fy=self.fy * scale_y,
            cx=self.cx * scale_x,
            cy=self.cy * scale_y,
            width=new_width,
            height=new_height,
        )

    def rays_for_pixels(self, camera_indices: Tensor, pixel_xy: Tensor) -> RayBundle:
        """Rays through pixel coordinates `pixel_xy` [num_rays, 2] (x, y; pixel centers at +0.5).

        `camera_indices` [num_rays] selects the camera of each ray. Distortion must already be
        removed from the images (pinhole model).
        """
        camera_indices = camera_indices.long()
        x = (pixel_xy[:, 0] - self.cx[camera_indices]) / self.fx[camera_indices]
        y = (pixel_xy[:, 1] - self.cy[camera_indices]) / self.fy[camera_indices]
        directions_camera = torch.stack([x, y, torch.ones_like(x)], dim=-1)  # [num_rays, 3]
        poses = self.camera_to_worlds[camera_indices]  # [num_rays, 3, 4]
        directions = torch.einsum("rij,rj->ri", poses[:, :, :3], directions_camera)
        directions = directions / directions.norm(dim=-1, keepdim=True)
        return RayBundle(
            origins=poses[:, :, 3].clone(),
            directions=directions,
            camera_indices=camera_indices[:, None],
        )

    def rays_for_image(self, camera_index: int) -> RayBundle:
        """All rays of one image, in row-major pixel order: [height * width]."""
        width, height = int(self.width[camera_index]), int(self.height[camera_index])
        device = self.camera_to_worlds.device
        ys, xs = torch.meshgrid(
            torch.arange(height, device=device), torch.arange(width, device=device), indexing="ij"
        )
        pixel_xy = torch.stack([xs.reshape(-1), ys.reshape(-1)], dim=-1).float() + 0.5
        indices = torch.full((pixel_xy.shape[0],), camera_index, dtype=torch.long, device=device)
        return self.rays_for_pixels(indices, pixel_xy)


def undistort_image(image: np.ndarray, intrinsics: np.ndarray, distortion: np.ndarray, nearest: bool = False) -> np.ndarray:
    """Remove OpenCV distortion (k1, k2, p1, p2) from an image, keeping the same intrinsics."""
    import cv2

    if not np.any(distortion):
        return image
    interpolation = cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR
    height, width = image.shape[:2]
    # OpenCV puts the first pixel's center at 0, COLMAP at 0.5.
    opencv_intrinsics = intrinsics.copy()
    opencv_intrinsics[:2, 2] -= 0.5
    map_x, map_y = cv2.initUndistortRectifyMap(
        opencv_intrinsics,
        np.asarray(distortion, dtype=np.float64),
        None,
        opencv_intrinsics,
        (width, height),
        cv2.CV_32FC1,
    )
    return cv2.remap(image, map_x, map_y, interpolation, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
