"""Empty-space skipping: a grid of the cells near the surface over the foreground cube, seeded from
the SfM points and refreshed from the SDF, so that rays spend their samples where the surface is
(NeuralRecon-W's voxel-guided sampling; the occupancy grid of instant-nsr-pl and NeuS2)."""

from __future__ import annotations

import math
from typing import Callable, Tuple

import torch
from torch import Tensor, nn

from cpast_method.model_components.neus_sampler import invert_cdf

REFRESH_CHUNK = 65536  # SDF queries per batch when refreshing: bounded memory at any resolution


class OccupancyGrid(nn.Module):
    """`resolution`^3 cells over [-bound, bound]^3. All cells start occupied (no skipping until
    the first refresh); `refresh` keeps the cells where |SDF| is within `threshold` cell diagonals
    of zero, grown by `dilation` cells, plus the seeded cells (the SfM points: what the photos
    agree is surface stays sampled even while the SDF has not found it yet)."""

    def __init__(self, resolution: int, bound: float, dilation: int = 1):
        super().__init__()
        self.resolution = resolution
        self.bound = bound
        self.dilation = dilation
        cells = (resolution,) * 3
        # Saved with the model: a checkpoint renders with the grid it was trained with.
        self.register_buffer("occupied", torch.ones(cells, dtype=torch.bool))
        self.register_buffer("seeded", torch.zeros(cells, dtype=torch.bool), persistent=False)

    @property
    def cell_size(self) -> float:
        return 2.0 * self.bound / self.resolution

    def cell_indices(self, positions: Tensor) -> Tensor:  # [n, 3] -> [n] flat cell index
        """The cell holding each position (positions outside the cube: the nearest border cell)."""
        ijk = ((positions + self.bound) / self.cell_size).floor().long().clamp(0, self.resolution - 1)
        return (ijk[:, 0] * self.resolution + ijk[:, 1]) * self.resolution + ijk[:, 2]

    def cell_centers(self) -> Tensor:  # [resolution^3, 3], in the order of cell_indices
        axis = (torch.arange(self.resolution, device=self.occupied.device) + 0.5) * self.cell_size - self.bound
        return torch.stack(torch.meshgrid(axis, axis, axis, indexing="ij"), dim=-1).reshape(-1, 3)

    def _dilate(self, cells: Tensor) -> Tensor:  # [R, R, R] bool -> same, grown by `dilation` cells
        if self.dilation == 0:
            return cells
        size = 2 * self.dilation + 1
        grown = nn.functional.max_pool3d(cells[None, None].float(), size, stride=1, padding=self.dilation)
        return grown[0, 0] > 0

    @torch.no_grad()
    def seed(self, points: Tensor) -> None:
        """Mark the cells holding `points` [n, 3] (those inside the cube) and their neighbours."""
        inside = (points.abs() <= self.bound).all(dim=-1)
        cells = torch.zeros(self.resolution**3, dtype=torch.bool, device=self.seeded.device)
        cells[self.cell_indices(points[inside].to(cells.device))] = True
        self.seeded.copy_(self._dilate(cells.view_as(self.seeded)))

    @torch.no_grad()
    def refresh(self, sdf_fn: Callable[[Tensor], Tensor], threshold: float) -> None:
        """Occupied := cells whose center has |SDF| < threshold * cell diagonal, dilated, plus the
        seeds. Only cells that reach into the scene sphere (radius `bound`) are queried."""
        centers = self.cell_centers()
        half_diagonal = 0.5 * math.sqrt(3.0) * self.cell_size
        candidates = torch.nonzero(centers.norm(dim=-1) <= self.bound + half_diagonal)[:, 0]
        near_surface = torch.zeros(centers.shape[0], dtype=torch.bool, device=centers.device)
        for start in range(0, candidates.shape[0], REFRESH_CHUNK):
            chunk = candidates[start : start + REFRESH_CHUNK]
            sdf = sdf_fn(centers[chunk]).reshape(-1)
            near_surface[chunk] = sdf.abs() < threshold * 2.0 * half_diagonal
        self.occupied.copy_(self._dilate(near_surface.view_as(self.occupied)) | self.seeded)

    def _cell_crossings(self, origins: Tensor, directions: Tensor, nears: Tensor, fars: Tensor) -> Tensor:
        """Sorted distances [num_rays, 3 * (resolution + 1) + 2] where each ray crosses a cell
        face, clamped to [near, far] and with near and far: each segment lies in one cell."""
        planes = torch.arange(self.resolution + 1, device=origins.device) * self.cell_size - self.bound  # [R + 1]
        safe = torch.where(directions.abs() > 1e-12, directions, torch.full_like(directions, 1e-12))  # parallel: far away
        crossings = (planes - origins[..., None]) / safe[..., None]  # [r, 3, R + 1]
        crossings = torch.clamp(crossings.reshape(origins.shape[0], -1), min=nears, max=fars)
        return torch.sort(torch.cat([nears, crossings, fars], dim=-1), dim=-1).values

    @torch.no_grad()
    def sample_distances(
        self, origins: Tensor, directions: Tensor, nears: Tensor, fars: Tensor, num_samples: int, perturb: bool
    ) -> Tuple[Tensor, Tensor]:
        """Stratified distances spread evenly over the occupied cells along each ray's [near, far]
        (over all of it where the ray meets no occupied cell) and their spacing along them:
        [num_rays, num_samples], [num_rays, 1]."""
        edges = self._cell_crossings(origins, directions, nears, fars)  # [r, e]
        mids = 0.5 * (edges[:, 1:] + edges[:, :-1])  # [r, e - 1]
        positions = origins[:, None, :] + directions[:, None, :] * mids[..., None]
        hits = self.occupied.reshape(-1)[self.cell_indices(positions.reshape(-1, 3))].reshape(mids.shape)
        lengths = edges[:, 1:] - edges[:, :-1]
        occupied_lengths = lengths * hits
        fallback = occupied_lengths.sum(dim=-1, keepdim=True) <= 0  # [r, 1]
        mass = torch.cumsum(torch.where(fallback, lengths, occupied_lengths), dim=-1)  # [r, e - 1]
        total = mass[:, -1:].clamp(min=1e-12)  # rays missing the sphere have no length at all
        cdf = torch.cat([torch.zeros_like(total), mass / total], dim=-1)  # [r, e], ends at exactly 1
        offsets = torch.rand(mids.shape[0], num_samples, device=origins.device) if perturb else torch.full((mids.shape[0], num_samples), 0.5, device=origins.device)
        u = ((torch.arange(num_samples, device=origins.device) + offsets) / num_samples).clamp(max=1.0 - 1e-6)
        return invert_cdf(edges, cdf, u), total / num_samples
