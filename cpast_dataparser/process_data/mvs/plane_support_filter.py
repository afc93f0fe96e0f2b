"""A depth stays only where its neighbours lie on its plane.

PatchMatch leaves depths in the sky and on other blank areas that one source happens to match
(two grains of film correlate), scattered pixels that COLMAP's filter and fusion keep when a
second photo happens to agree; the surfaces come in patches. This is the speckle filter of
stereo matchers (OpenCV's filterSpeckles) made plane-aware: a neighbour supports a pixel when
its depth is within `max_relative_error` of the depth the pixel's plane predicts along the
neighbour's ray, so slanted walls and the ground keep theirs. Measured in docs/dense.md."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from cpast_dataparser.process_data.mvs.patch_match import DepthNormalMap

SUPPORT_RADIUS = 2
"""The 5 x 5 window around a pixel: wider than a grain of the sky, narrower than a wall's patch at 400 px."""
MAX_RELATIVE_ERROR = 0.01
"""A neighbour on the plane within 1% of its depth: fusion's max_depth_error."""
MIN_RAY_COSINE = 1e-6
"""A neighbour's ray (almost) parallel to the pixel's plane meets it nowhere: no support."""


def plane_support(maps: DepthNormalMap, rays: torch.Tensor, radius: int, max_relative_error: float) -> torch.Tensor:
    """[H, W] int: the neighbours in the (2 radius + 1)^2 window whose depth lies on the pixel's
    plane (the pixel itself not counted). `rays` [H, W, 3]: K^-1 p of every pixel (z = 1)."""
    height, width = maps.depth.shape
    size = 2 * radius + 1

    def windows(image: torch.Tensor) -> torch.Tensor:  # [C, H, W] -> [C, size * size, H, W]
        padded = F.pad(image[None], (radius,) * 4)  # zero depth outside the photo: no support
        return F.unfold(padded, size).view(image.shape[0], size * size, height, width)

    normal = maps.normal.permute(2, 0, 1)  # [3, H, W]
    plane_offset = (normal * rays.permute(2, 0, 1)).sum(dim=0) * maps.depth  # [H, W]: n . X of the pixel
    neighbour_rays = windows(rays.permute(2, 0, 1))  # [3, size^2, H, W]
    neighbour_depths = windows(maps.depth[None])[0]  # [size^2, H, W]
    ray_cosine = (normal[:, None] * neighbour_rays).sum(dim=0)  # [size^2, H, W]: n . r_q
    meets = ray_cosine.abs() > MIN_RAY_COSINE
    predicted = plane_offset[None] / torch.where(meets, ray_cosine, torch.ones_like(ray_cosine))  # depth of the plane along r_q
    on_plane = meets & (neighbour_depths > 0) & ((neighbour_depths - predicted).abs() <= max_relative_error * neighbour_depths)
    return on_plane.sum(dim=0) - (maps.depth > 0).long()  # the centre always lies on its own plane


def keep_supported_depths(maps: DepthNormalMap, rays: torch.Tensor, min_support: int, radius: int = SUPPORT_RADIUS,
                          max_relative_error: float = MAX_RELATIVE_ERROR) -> DepthNormalMap:
    """The maps with depth 0 (normal 0, cost inf) where fewer than `min_support` neighbours lie on
    the pixel's plane; min_support 0 keeps every depth."""
    if min_support <= 0:
        return maps
    isolated = (maps.depth > 0) & (plane_support(maps, rays, radius, max_relative_error) < min_support)
    return DepthNormalMap(maps.depth.masked_fill(isolated, 0.0), maps.normal.masked_fill(isolated[..., None], 0.0),
                          maps.cost.masked_fill(isolated, float("inf")))
