"""Draws training rays uniformly from the usable (unmasked) pixels of all photos."""

from __future__ import annotations

import torch
from torch import Tensor

from cpast_studio.data.image_dataset import PixelTable


class PixelSampler:
    def __init__(self, pixels: PixelTable, num_rays_per_batch: int):
        self.pixels = pixels
        self.num_rays_per_batch = num_rays_per_batch

    def sample_indices(self, generator: torch.Generator) -> Tensor:  # [num_rays] into the table
        return torch.randint(0, len(self.pixels), (self.num_rays_per_batch,), generator=generator)
