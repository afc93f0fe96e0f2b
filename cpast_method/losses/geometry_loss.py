"""The paper's geometry loss (eq. 3): lambda * mean |SDF(x)| over the points of a point cloud
visible from one image of the batch.

Interface (any SDF method can use it): an SDF query `sdf_fn(positions [n, 3]) -> [n, 1]`, the
image index of each ray in the batch `[num_rays]`, and a VisiblePointCloud (COLMAP's dense
fused.ply + .vis, or the sparse points and their tracks) -> a scalar loss.
"""

from __future__ import annotations

import math
from typing import Callable

import torch
from torch import Tensor, nn

from cpast_studio.data.point_cloud import VisiblePointCloud


class PointCloudSDFLoss(nn.Module):
    """Pulls the zero level set onto the points seen by a random image of the batch."""

    def __init__(self, points: VisiblePointCloud, weight: float = 0.1, num_points: int = 4096, learnable_weight: bool = False):
        super().__init__()
        self.points = points
        self.num_points = num_points
        self.learnable_weight = learnable_weight
        if learnable_weight:
            # Homoscedastic uncertainty weighting (Kendall et al. 2018): the loss is
            # l / (2 sigma^2) + log sigma, so the weight 1 / (2 sigma^2) starts at `weight` and
            # is learned without collapsing to zero.
            self.log_sigma = nn.Parameter(torch.tensor(0.5 * math.log(1.0 / (2.0 * weight))))
        else:
            self.weight = weight

    def current_weight(self) -> Tensor:
        if self.learnable_weight:
            return 0.5 * torch.exp(-2.0 * self.log_sigma)
        return torch.tensor(self.weight)

    def sample_points(self, image_indices: Tensor) -> Tensor:  # [num_rays] -> [k, 3]
        """Up to num_points of the points visible from one randomly chosen image of the batch."""
        device = image_indices.device
        image = int(image_indices[torch.randint(len(image_indices), (1,), device=device)])
        visible = self.points.indices_visible_from(image)
        if len(visible) > self.num_points:
            visible = visible[torch.randperm(len(visible), device=visible.device)[: self.num_points]]
        return self.points.positions[visible].to(device)

    def forward(self, sdf_fn: Callable[[Tensor], Tensor], image_indices: Tensor) -> Tensor:
        positions = self.sample_points(image_indices)
        if positions.shape[0] == 0:
            return torch.zeros((), device=image_indices.device)
        mean_abs_sdf = sdf_fn(positions).abs().mean()
        if self.learnable_weight:
            return 0.5 * torch.exp(-2.0 * self.log_sigma) * mean_abs_sdf + self.log_sigma
        return self.weight * mean_abs_sdf
