"""Free-space loss (space carving; not in the paper): a point seen by an image tells where the
surface is (the geometry loss) and also that the segment from that image's camera to the point
is empty. This loss keeps the SDF positive along such segments: mean relu(-SDF(x)) over random
positions x on them, stopping `surface_margin` short of the point.

It removes surface that the photometric loss puts in front of what the cameras saw, such as a
colonnade's porch filled in, where the geometry loss alone says nothing.

Interface (any SDF method can use it): an SDF query `sdf_fn(positions [n, 3]) -> [n, 1]`, the
image index of each ray in the batch `[num_rays]`, a VisiblePointCloud and each image's camera
center -> a scalar loss.
"""

from __future__ import annotations

from typing import Callable, Literal

import torch
from torch import Tensor, nn

from cpast_method.losses.geometry_loss import draw_observations
from cpast_studio.data.point_cloud import VisiblePointCloud
from cpast_studio.data.scene_box import SceneBox


class FreeSpaceSDFLoss(nn.Module):
    """weight * mean relu(-SDF) at num_samples positions a step, each on the segment from a
    camera to a point it sees (drawn as the geometry loss draws its points)."""

    def __init__(self, points: VisiblePointCloud, camera_centers: Tensor, scene_box: SceneBox, weight: float = 0.25,
                 num_samples: int = 4096, surface_margin: float = 0.02, points_from: Literal["one-image", "batch"] = "batch"):
        super().__init__()
        # not persistent: checkpoints hold weights, the points and cameras come from the workspace
        self.register_buffer("positions", points.positions, persistent=False)  # [num_points, 3]
        self.register_buffer("offsets", points.offsets, persistent=False)  # [num_images + 1]
        self.register_buffer("point_indices", points.point_indices, persistent=False)  # [num_observations]
        self.register_buffer("camera_centers", camera_centers.float(), persistent=False)  # [num_images, 3]
        self.weight, self.num_samples, self.points_from = weight, num_samples, points_from
        self.surface_margin = surface_margin  # scene units: beyond the points' noise and the surface's own band
        self.scene_box = scene_box  # the SDF is only learned inside its sphere

    def sample_free_positions(self, image_indices: Tensor):  # [num_rays] -> [num_samples, 3], [num_samples] bool
        """Positions on camera-to-point segments, denser near the point (where surfaces in front
        of it are likely), inside the sphere and at least surface_margin from the point."""
        point_ids, images, valid = draw_observations(self.offsets, self.point_indices, image_indices, self.num_samples, self.points_from)
        points = self.positions[point_ids]  # [n, 3]
        to_camera = self.camera_centers[images] - points  # [n, 3]
        camera_distance = to_camera.norm(dim=-1).clamp(min=1e-9)  # [n]
        directions = to_camera / camera_distance[:, None]
        _, sphere_exit = self.scene_box.near_far_in_sphere(points, directions)  # [n, 1]
        reach = torch.minimum(camera_distance, sphere_exit[:, 0])  # [n]
        fraction = torch.rand(self.num_samples, device=points.device) ** 2  # [n], quadratic: more samples near the point
        distances = self.surface_margin + fraction * (reach - self.surface_margin).clamp(min=0.0)
        inside = points.norm(dim=-1) < self.scene_box.sphere_radius  # [n]
        return points + distances[:, None] * directions, valid & inside & (reach > self.surface_margin)

    def forward(self, sdf_fn: Callable[[Tensor], Tensor], image_indices: Tensor) -> Tensor:
        if self.point_indices.numel() == 0:
            return torch.zeros((), device=image_indices.device)
        positions, valid = self.sample_free_positions(image_indices)
        inside_surface = torch.relu(-sdf_fn(positions).squeeze(-1)) * valid.float()  # [n], > 0 where free space is solid
        return self.weight * inside_surface.sum() / valid.float().sum().clamp(min=1.0)
