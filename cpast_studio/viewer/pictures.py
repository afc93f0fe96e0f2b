"""What the viewer shows of a render: one picture per render mode, and the depth viser
composites its scene (frustums, points) with."""

from __future__ import annotations

from typing import Callable, Dict

import numpy as np
import torch
from torch import Tensor

from cpast_studio.utils.render_pictures import DEPTH_MIN_ACCUMULATION, depth_picture, gray_photo_picture, normal_picture, rgb_picture

FAR_DEPTH = 100.0  # depth of background pixels: behind every scene element (normalized frame)


RENDER_MODES: Dict[str, Callable[[Dict[str, Tensor]], Tensor]] = {
    "RGB": rgb_picture,
    "Normal": normal_picture,
    "Depth": depth_picture,
    "Gray photo": gray_photo_picture,
}
"""Render modes of the panel (RGB with the chosen appearance; normals as (n + 1) / 2; depth in
turbo colors, near blue, far red; the RGB render's luminance)."""


def to_uint8(picture: Tensor) -> np.ndarray:  # [h, w, 3] in [0, 1] -> uint8
    return np.ascontiguousarray((picture.clamp(0, 1) * 255.0 + 0.5).to(torch.uint8).numpy())


def composite_depth(outputs: Dict[str, Tensor], cosines: Tensor) -> np.ndarray:  # -> float32 [h, w]
    """Depth along the optical axis of the surface (`cosines` [h, w] of the rays, see
    view_cameras.ray_cosines); FAR_DEPTH where the foreground is not opaque."""
    accumulation = outputs["accumulation"][..., 0]  # [h, w]
    depth = outputs["depth"][..., 0] / accumulation.clamp(min=1e-6) * cosines
    depth = torch.where(accumulation >= DEPTH_MIN_ACCUMULATION, depth, torch.full_like(depth, FAR_DEPTH))
    return depth.float().numpy()
