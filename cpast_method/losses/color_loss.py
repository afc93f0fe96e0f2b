"""Photometric losses: the usual RGB loss, the paper's color appearance embedding loss, and
cpast's chroma term for the color photos.

Interface (any SDF or NeRF method can use it): rendered RGB [num_rays, 3], the photo's pixel
[num_rays, 3] and whether the ray's photo is gray [num_rays] -> a scalar loss.
"""

from __future__ import annotations

from typing import Literal

import torch
from torch import Tensor

from cpast_studio.utils.colors import luminance

ColorLossMode = Literal["rgb", "luminance"]


def rgb_loss(rendered: Tensor, target: Tensor, is_gray: Tensor) -> Tensor:
    """Earlier practice: gray photos count as RGB with three equal channels; 1/2 |C - C'|^2."""
    return 0.5 * ((rendered - target) ** 2).sum(dim=-1).mean()


def color_appearance_loss(rendered: Tensor, target: Tensor, is_gray: Tensor) -> Tensor:
    """The paper's eq. 6: gray rays compare luminance, color rays all three channels."""
    gray_error = (luminance(target) - luminance(rendered)) ** 2  # [num_rays]
    color_error = ((target - rendered) ** 2).sum(dim=-1)  # [num_rays]
    return 0.5 * torch.where(is_gray, gray_error, color_error).mean()


def relative_chroma_loss(rendered: Tensor, target: Tensor, is_gray: Tensor, min_luminance: float = 0.02) -> Tensor:
    """Color rays' chroma relative to their luminance, |C / g(C) - C' / g(C')|^2: the RGB error
    weighs a dark surface's hue by its luminance squared, so slate and shadow took their bright
    neighbours' hue. Rays darker than min_luminance (no usable hue) and gray rays add nothing."""
    target_luminance = luminance(target)
    keep = (~is_gray) & (target_luminance > min_luminance)  # [num_rays]
    relative_error = rendered / luminance(rendered).clamp_min(1e-4)[:, None] - target / target_luminance.clamp_min(1e-4)[:, None]
    return torch.where(keep, (relative_error**2).sum(dim=-1), 0.0).sum() / keep.sum().clamp_min(1)


def color_loss(mode: ColorLossMode, rendered: Tensor, target: Tensor, is_gray: Tensor) -> Tensor:
    return color_appearance_loss(rendered, target, is_gray) if mode == "luminance" else rgb_loss(rendered, target, is_gray)
