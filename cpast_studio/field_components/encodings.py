"""Position encodings: NeRF's frequency encoding and a pure-torch multiresolution hash grid."""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class FrequencyEncoding(nn.Module):
    """x -> [x, sin(2^k x), cos(2^k x)] for k < num_frequencies (NeRF / NeuS)."""

    def __init__(self, in_dim: int, num_frequencies: int, include_input: bool = True):
        super().__init__()
        self.in_dim = in_dim
        self.num_frequencies = num_frequencies
        self.include_input = include_input
        self.register_buffer("frequencies", 2.0 ** torch.arange(num_frequencies), persistent=False)

    @property
    def out_dim(self) -> int:
        return self.in_dim * (2 * self.num_frequencies + int(self.include_input))

    def forward(self, x: Tensor) -> Tensor:  # [..., in_dim] -> [..., out_dim]
        scaled = (x[..., None] * self.frequencies).flatten(-2)  # [..., in_dim * num_frequencies]
        parts = [torch.sin(scaled), torch.cos(scaled)]
        if self.include_input:
            parts.insert(0, x)
        return torch.cat(parts, dim=-1)


# Primes of instant-ngp's spatial hash: decorrelate the three axes.
_HASH_PRIMES = (1, 2654435761, 805459861)


class HashEncoding(nn.Module):
    """Multiresolution hash grid (instant-ngp), trilinear, in pure torch so it runs anywhere.

    Input positions are expected in [-bound, bound]^3. Coarse levels whose grid fits in the
    table are indexed densely (no collisions); finer levels are hashed.
    """

    def __init__(
        self,
        num_levels: int = 16,
        features_per_level: int = 2,
        log2_hashmap_size: int = 19,
        base_resolution: int = 16,
        max_resolution: int = 2048,
        bound: float = 1.0,
        init_scale: float = 1e-4,
    ):
        super().__init__()
        self.num_levels = num_levels
        self.features_per_level = features_per_level
        self.bound = bound
        growth = math.exp((math.log(max_resolution) - math.log(base_resolution)) / max(num_levels - 1, 1))
        self.resolutions = [int(math.floor(base_resolution * growth**level)) for level in range(num_levels)]
        table_size = 2**log2_hashmap_size
        level_sizes = [min(table_size, (resolution + 1) ** 3) for resolution in self.resolutions]
        offsets = torch.tensor([0] + level_sizes).cumsum(0)
        self.table = nn.Parameter(torch.empty(int(offsets[-1]), features_per_level).uniform_(-init_scale, init_scale))
        # Per-level constants, broadcast over [num_points, num_levels, 8 corners].
        self.register_buffer("level_resolution", torch.tensor(self.resolutions, dtype=torch.float32), persistent=False)
        self.register_buffer("level_size", torch.tensor(level_sizes), persistent=False)
        self.register_buffer("level_offset", offsets[:-1].clone(), persistent=False)
        dense = torch.tensor([(r + 1) ** 3 <= size for r, size in zip(self.resolutions, level_sizes)])
        self.register_buffer("level_is_dense", dense, persistent=False)
        corners = torch.tensor([[i >> 2 & 1, i >> 1 & 1, i & 1] for i in range(8)])  # [8, 3], x-major
        self.register_buffer("corner_offsets", corners, persistent=False)

    @property
    def out_dim(self) -> int:
        return self.num_levels * self.features_per_level

    def _table_indices(self, corner_cells: Tensor) -> Tensor:  # [n, levels, 8, 3] -> [n, levels, 8]
        x, y, z = corner_cells.unbind(-1)
        side = (self.level_resolution.long() + 1)[:, None]  # [levels, 1]
        dense_index = (x * side + y) * side + z
        hashed_index = (x * _HASH_PRIMES[0]) ^ (y * _HASH_PRIMES[1]) ^ (z * _HASH_PRIMES[2])
        index = torch.where(self.level_is_dense[:, None], dense_index, hashed_index % self.level_size[:, None])
        return index + self.level_offset[:, None]

    def forward(self, positions: Tensor) -> Tensor:  # [n, 3] -> [n, num_levels * features]
        unit = ((positions + self.bound) / (2 * self.bound)).clamp(0.0, 1.0)  # [n, 3]
        scaled = unit[:, None, :] * self.level_resolution[None, :, None]  # [n, levels, 3]
        cell = torch.minimum(torch.floor(scaled), self.level_resolution[None, :, None] - 1)
        fraction = scaled - cell  # [n, levels, 3], differentiable in positions
        corner_cells = cell.long()[:, :, None, :] + self.corner_offsets  # [n, levels, 8, 3]
        # Trilinear weights as an outer product (cheap to differentiate twice for the eikonal term).
        wx, wy, wz = (torch.stack([1.0 - fraction[..., axis], fraction[..., axis]], dim=-1) for axis in range(3))
        weights = (wx[..., :, None, None] * wy[..., None, :, None] * wz[..., None, None, :]).flatten(-3)  # [n, levels, 8]
        corner_features = self.table[self._table_indices(corner_cells)]  # [n, levels, 8, f]
        features = torch.einsum("nlc,nlcf->nlf", weights, corner_features)
        return features.reshape(positions.shape[0], -1)
