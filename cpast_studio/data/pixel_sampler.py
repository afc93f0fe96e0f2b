"""Draws training rays from the usable (unmasked) pixels of all photos: uniformly, or with a
minimum share from the color photos (archives hold few; without it their rays are rare)."""

from __future__ import annotations

import torch
from torch import Tensor

from cpast_studio.data.image_dataset import PixelTable
from cpast_studio.utils.errors import CpastUserError


class PixelSampler:
    def __init__(self, pixels: PixelTable, num_rays_per_batch: int, is_gray: Tensor, color_ray_share: float = 0.0):
        """`is_gray` bool [num_images]; `color_ray_share` of each batch comes from the color photos'
        pixels (when there are any), the rest from all pixels."""
        if not 0.0 <= color_ray_share <= 1.0:
            raise CpastUserError(f"--pipeline.datamanager.color-ray-share {color_ray_share}: must lie between 0 and 1")
        self.pixels = pixels
        self.num_rays_per_batch = num_rays_per_batch
        self.num_color_rays = 0
        if color_ray_share > 0.0:
            color_images = torch.nonzero(~is_gray)[:, 0]  # [num_color_images]
            counts = pixels.offsets[color_images + 1] - pixels.offsets[color_images]
            if counts.sum() > 0:
                self.num_color_rays = round(color_ray_share * num_rays_per_batch)
                self.color_starts = pixels.offsets[color_images]  # [num_color_images]: first row of each
                self.color_ends = torch.cumsum(counts, 0)  # [num_color_images]: color pixels up to each one's end
                self.color_firsts = self.color_ends - counts  # [num_color_images]: color pixels before each one

    def sample_indices(self, generator: torch.Generator) -> Tensor:  # [num_rays] into the table
        if self.num_color_rays == 0:
            return torch.randint(0, len(self.pixels), (self.num_rays_per_batch,), generator=generator)
        anywhere = torch.randint(0, len(self.pixels), (self.num_rays_per_batch - self.num_color_rays,), generator=generator)
        picks = torch.randint(0, int(self.color_ends[-1]), (self.num_color_rays,), generator=generator)  # among the color pixels
        image = torch.searchsorted(self.color_ends, picks, right=True)  # [num_color_rays]: which color photo
        rows = self.color_starts[image] + picks - self.color_firsts[image]
        return torch.cat([anywhere, rows])
