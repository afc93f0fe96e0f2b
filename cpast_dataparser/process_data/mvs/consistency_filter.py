"""COLMAP's filter of a depth map (patch_match_stereo's --PatchMatchStereo.filter): a pixel keeps
its depth where at least `min_num_consistent` source photos agree with it: the source's own
depth there maps back within `max_reprojection_error` pixels of it, the window matches there
(NCC at least `min_ncc`) and the two rays meet at `min_triangulation_angle` or more."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from cpast_dataparser.process_data.mvs.patch_match import DepthNormalMap
from cpast_dataparser.process_data.mvs.photo_consistency import PhotoConsistency


@dataclass
class FilterOptions:
    min_ncc: float
    min_triangulation_angle: float  # degrees
    min_num_consistent: int
    max_reprojection_error: float  # pixels


def filter_depth_map(maps: DepthNormalMap, consistency: PhotoConsistency, options: FilterOptions) -> DepthNormalMap:
    """The maps with depth 0 (and normal 0) where too few sources agree; `consistency` must hold
    the sources' depth maps."""
    depth = maps.depth.reshape(-1)
    pixels = torch.nonzero(depth > 0).squeeze(1)
    costs = consistency.view_costs(pixels, depth[pixels], maps.normal.reshape(-1, 3)[pixels])
    points = consistency.rays(pixels) * depth[pixels, None]  # [n, 3], reference camera frame
    to_sources = consistency.source_centers[:, None, :] - points[None]  # [K, n, 3]
    cosine = -(to_sources * points[None]).sum(dim=2) / (to_sources.norm(dim=2) * points.norm(dim=1)[None]).clamp(min=1e-12)
    agree = ((costs.reprojection_error <= options.max_reprojection_error)
             & (costs.photometric <= 1.0 - options.min_ncc)
             & (cosine <= np.cos(np.radians(options.min_triangulation_angle))))  # [K, n]
    rejected = pixels[agree.sum(dim=0) < options.min_num_consistent]
    kept_depth, kept_normal, kept_cost = maps.depth.clone(), maps.normal.clone(), maps.cost.clone()
    kept_depth.view(-1)[rejected] = 0.0
    kept_normal.view(-1, 3)[rejected] = 0.0
    kept_cost.view(-1)[rejected] = float("inf")
    return DepthNormalMap(kept_depth, kept_normal, kept_cost)
