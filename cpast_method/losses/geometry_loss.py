"""The paper's geometry loss (eq. 3): lambda * mean |SDF(x)| over the points of a point cloud
visible from one image of the batch (or from the images of the batch's rays).

Interface (any SDF method can use it): an SDF query `sdf_fn(positions [n, 3]) -> [n, 1]`, the
image index of each ray in the batch `[num_rays]`, and a VisiblePointCloud (COLMAP's dense
fused.ply + .vis, or the sparse points and their tracks) -> a scalar loss.
"""

from __future__ import annotations

import math
from typing import Callable, Literal, Tuple

import torch
from torch import Tensor, nn

from cpast_studio.data.point_cloud import VisiblePointCloud


def draw_observations(
    offsets: Tensor,  # [num_images + 1], CSR offsets into point_indices
    point_indices: Tensor,  # [num_observations]
    image_indices: Tensor,  # [num_rays], the batch's images
    num_draws: int,
    points_from: Literal["one-image", "batch"],
) -> Tuple[Tensor, Tensor, Tensor]:  # point ids [num_draws], their images [num_draws], valid [num_draws]
    """Draws (with replacement) of (point, image that sees it): all from one random image of the
    batch, or each from a random ray's image. `valid` is False where the image sees no point.
    Everything stays on the device: no value is read back to the host."""
    device = offsets.device
    # [1]-shaped indices, not 0-d: indexing with a 0-d tensor reads its value on the host
    num_images_drawn = 1 if points_from == "one-image" else num_draws
    images = image_indices.to(device)[torch.randint(len(image_indices), (num_images_drawn,), device=device)]
    first, end = offsets[images], offsets[images + 1]  # [1] or [num_draws]
    # float64: exact enough for any count of points an image sees
    draws = first + (torch.rand(num_draws, device=device, dtype=torch.float64) * (end - first)).long()
    draws = torch.minimum(draws, (end - 1).clamp(min=0))  # in range even for an image that sees nothing
    return point_indices[draws], images.expand(num_draws), (end > first).expand(num_draws)


class PointCloudSDFLoss(nn.Module):
    """Pulls the zero level set onto the points seen by a random image of the batch (the paper),
    or, with `points_from="batch"`, by the images of the batch's rays: each draw takes a random
    ray and a point its image sees. The points and their visibility are buffers (they move with
    the model), and the draw happens on the model's device without reading anything back to the
    host: a CUDA step never waits on it."""

    def __init__(self, points: VisiblePointCloud, weight: float = 0.1, num_points: int = 4096, learnable_weight: bool = False,
                 points_from: Literal["one-image", "batch"] = "one-image"):
        super().__init__()
        self.points = points  # the cloud it draws from (the buffers below are its tensors)
        # not persistent: checkpoints hold weights, the points come from the workspace
        self.register_buffer("positions", points.positions, persistent=False)  # [num_points, 3]
        self.register_buffer("offsets", points.offsets, persistent=False)  # [num_images + 1]
        self.register_buffer("point_indices", points.point_indices, persistent=False)  # [num_observations]
        self.num_points = num_points
        self.points_from = points_from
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

    def sample_points(self, image_indices: Tensor) -> Tuple[Tensor, Tensor]:  # [num_rays] -> [num_points, 3], [num_points]
        """num_points draws, with replacement, of points visible from one random image of the
        batch (or from each draw's random ray's image), and whether each draw's image sees any
        point (if not, that draw means nothing)."""
        point_ids, _, valid = draw_observations(self.offsets, self.point_indices, image_indices, self.num_points, self.points_from)
        return self.positions[point_ids], valid

    def forward(self, sdf_fn: Callable[[Tensor], Tensor], image_indices: Tensor) -> Tensor:
        if self.point_indices.numel() == 0:
            return torch.zeros((), device=image_indices.device)
        positions, valid = self.sample_points(image_indices)
        valid = valid.float()  # [num_points]
        num_valid = valid.sum()
        mean_abs_sdf = (sdf_fn(positions).abs().squeeze(-1) * valid).sum() / num_valid.clamp(min=1.0)
        if self.learnable_weight:
            loss = 0.5 * torch.exp(-2.0 * self.log_sigma) * mean_abs_sdf + self.log_sigma
        else:
            loss = self.weight * mean_abs_sdf
        return torch.where(num_valid > 0, loss, torch.zeros_like(loss))  # no image of the draw sees a point: no loss
