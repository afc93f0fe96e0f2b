"""Pictures of a model's render outputs (`get_outputs_for_camera`): RGB, normals, depth,
accumulation and the gray photo; what ns-render writes and the viewer shows."""

from __future__ import annotations

from typing import Callable, Dict

import cv2
import numpy as np
import torch
from torch import Tensor

from cpast_studio.utils.colors import luminance

DEPTH_MIN_ACCUMULATION = 0.5
"""Pixels less opaque than this are background: no depth of their own."""


def rgb_picture(outputs: Dict) -> Tensor:  # -> [h, w, 3] in [0, 1]
    return outputs["rgb"].clamp(0, 1)


def normal_picture(outputs: Dict) -> Tensor:  # -> [h, w, 3]: normal n as (n + 1) / 2
    return ((outputs["normal"] + 1.0) / 2.0).clamp(0, 1)


def accumulation_picture(outputs: Dict) -> Tensor:  # -> [h, w, 3] gray
    return outputs["accumulation"].clamp(0, 1).expand(-1, -1, 3)


def depth_picture(outputs: Dict) -> Tensor:
    """Expected depth of the foreground, near..far of this image -> turbo colors [h, w, 3];
    pixels of accumulation < DEPTH_MIN_ACCUMULATION black."""
    accumulation = outputs["accumulation"][..., 0]  # [h, w]
    foreground = accumulation >= DEPTH_MIN_ACCUMULATION
    picture = torch.zeros(*accumulation.shape, 3)
    if not foreground.any():
        return picture
    depth = outputs["depth"][..., 0] / accumulation.clamp(min=1e-6)  # [h, w]: depth of the surface hit
    near, far = depth[foreground].min(), depth[foreground].max()
    normalized = ((depth - near) / (far - near).clamp(min=1e-8)).clamp(0, 1)
    levels = (normalized.numpy() * 255.0 + 0.5).astype(np.uint8)
    colors = cv2.applyColorMap(levels, cv2.COLORMAP_TURBO)[..., ::-1].copy()  # BGR -> RGB, [h, w, 3]
    picture[foreground] = torch.from_numpy(colors).float()[foreground] / 255.0
    return picture


def gray_photo_picture(outputs: Dict) -> Tensor:  # -> [h, w, 3]
    """The render as a gray photo would record it: its luminance in all three channels."""
    return luminance(rgb_picture(outputs))[..., None].expand(-1, -1, 3)


PICTURES: Dict[str, Callable[[Dict], Tensor]] = {
    "rgb": rgb_picture,
    "normal": normal_picture,
    "depth": depth_picture,
    "accumulation": accumulation_picture,
}
