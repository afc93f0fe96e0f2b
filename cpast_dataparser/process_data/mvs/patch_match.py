"""PatchMatch stereo of one reference photo (Gipuma / ACMH style, batched in torch).

Every pixel holds a plane hypothesis (depth, normal) and its cost. Pixels are updated in a
red-black checkerboard: the red half, then the black half, each in one batch. A pixel tries
the planes of 8 neighbours of the other color, carried over to its own ray: in each of the four
directions the adjacent pixel, and the best (lowest cost) of the pixels 3, 5, ... `far_distance`
away (ACMH's adaptive checkerboard, on lines). Then it tries random refinements of its best
plane: depth perturbed, normal perturbed, both, and a new random plane, with perturbations
halving every iteration. A pixel keeps whichever hypothesis costs least.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Tuple

import torch

from cpast_dataparser.process_data.mvs.photo_consistency import PhotoConsistency

DIRECTIONS = ((-1, 0), (1, 0), (0, -1), (0, 1))
"""(row, column) steps of the propagation: up, down, left, right."""
MIN_GRAZING_COSINE = 0.05
"""A plane seen more edge-on than this (cosine between normal and ray) is not tried: its
homography is degenerate."""


@dataclass
class PatchMatchOptions:
    num_iterations: int
    far_distance: int
    depth_perturbation: float
    normal_perturbation: float
    separate_near: bool = False  # adjacent pixels as candidates of their own (8 candidates), else in the line (4)


@dataclass
class DepthNormalMap:
    depth: torch.Tensor  # [H, W], camera z; 0 where no depth
    normal: torch.Tensor  # [H, W, 3], camera frame, towards the camera
    cost: torch.Tensor  # [H, W]; inf where no depth


class PatchMatch:
    """Depth and normal maps of `consistency`'s reference photo."""

    def __init__(self, consistency: PhotoConsistency, depth_range: Tuple[float, float], valid: torch.Tensor,
                 options: PatchMatchOptions, generator: torch.Generator):
        self.consistency, self.options, self.generator = consistency, options, generator
        self.height, self.width = valid.shape
        self.depth_min, self.depth_max = depth_range
        device = valid.device
        self.device = device
        rows, columns = torch.meshgrid(torch.arange(self.height, device=device), torch.arange(self.width, device=device), indexing="ij")
        self.rows, self.columns = rows.reshape(-1), columns.reshape(-1)
        parity = (self.rows + self.columns) % 2
        flat_valid = valid.reshape(-1)
        self.colors = [torch.nonzero(flat_valid & (parity == color)).squeeze(1) for color in (0, 1)]
        self.active = torch.nonzero(flat_valid).squeeze(1)
        self.rays = consistency.rays(torch.arange(self.height * self.width, device=device))  # [H * W, 3]
        num_pixels = self.height * self.width
        self.depth = torch.zeros(num_pixels, device=device)
        self.normal = torch.zeros(num_pixels, 3, device=device)
        self.cost = torch.full((num_pixels,), float("inf"), device=device)

    def run(self, *starts: DepthNormalMap) -> DepthNormalMap:
        """Random planes, against which each pixel tries the planes of `starts` (maps of this
        size or half of it: a coarser level's result, sparse-point planes, an earlier pass's
        maps), then the iterations; the maps of the reference photo."""
        pixels = self.active
        depth, normal = self._random_depths(len(pixels)), self._random_normals(pixels)
        self.depth[pixels], self.normal[pixels] = depth, normal
        self.cost[pixels] = self.consistency.cost(pixels, depth, normal)
        for start in starts:
            if start.depth.shape != (self.height, self.width):
                start = self._upsampled(start)
            depth = start.depth.reshape(-1)[pixels]
            depth = torch.where(depth > 0, depth, torch.full_like(depth, float("nan")))
            self._try(pixels, depth[None], start.normal.reshape(-1, 3)[pixels][None])
        for iteration in range(self.options.num_iterations):
            scale = 0.5 ** iteration
            for pixels in self.colors:
                if len(pixels):
                    self._try(pixels, *self._neighbour_planes(pixels))
                    self._try(pixels, *self._refinements(pixels, scale))
        return self.result()

    def _upsampled(self, coarse: DepthNormalMap) -> DepthNormalMap:
        """A map of half this size carried to this one: each pixel takes the plane of the coarse
        pixel it lies in (a plane, n . X = const, is the same at every resolution)."""
        height, width = coarse.depth.shape
        row = torch.div(self.rows, 2, rounding_mode="floor").clamp(max=height - 1)
        column = torch.div(self.columns, 2, rounding_mode="floor").clamp(max=width - 1)
        normal = coarse.normal[row, column]  # [H * W, 3]
        plane = (coarse.depth * (coarse.normal * self._coarse_rays(height, width)).sum(dim=2))[row, column]  # [H * W]
        depth = plane / (normal * self.rays).sum(dim=1)
        depth = torch.where((coarse.depth[row, column] > 0) & torch.isfinite(depth) & (depth > 0), depth, torch.zeros_like(depth))
        return DepthNormalMap(depth.reshape(self.height, self.width), normal.reshape(self.height, self.width, 3), self.cost.reshape(self.height, self.width))

    def _coarse_rays(self, height: int, width: int) -> torch.Tensor:
        """Rays [h, w, 3] of the pixels of the half-size photo: their centers are at 2 x + 1 here."""
        consistency = self.consistency
        y, x = torch.meshgrid(torch.arange(height, device=self.device), torch.arange(width, device=self.device), indexing="ij")
        return torch.stack([(2.0 * x + 1 - consistency.cx) / consistency.fx, (2.0 * y + 1 - consistency.cy) / consistency.fy,
                            torch.ones(height, width, device=self.device)], dim=2)

    def result(self) -> DepthNormalMap:
        shape = (self.height, self.width)
        return DepthNormalMap(self.depth.reshape(shape).clone(), self.normal.reshape(*shape, 3).clone(), self.cost.reshape(shape).clone())

    def _try(self, pixels: torch.Tensor, depth: torch.Tensor, normal: torch.Tensor) -> None:
        """Keep, per pixel, the cheapest of its candidates (depth [C, n], normal [C, n, 3]) if it
        beats its current hypothesis."""
        num_candidates = depth.shape[0]
        rays = self.rays[pixels]  # [n, 3]
        usable = (torch.isfinite(depth) & (depth >= self.depth_min) & (depth <= self.depth_max)
                  & ((normal * rays).sum(dim=2) < -MIN_GRAZING_COSINE * rays.norm(dim=1)))  # [C, n]
        candidates = torch.nonzero(usable.reshape(-1)).squeeze(1)
        costs = torch.full((num_candidates * len(pixels),), float("inf"), device=self.device)
        flat_pixels = pixels.repeat(num_candidates)
        costs[candidates] = self.consistency.cost(flat_pixels[candidates], depth.reshape(-1)[candidates],
                                                  normal.reshape(-1, 3)[candidates])
        best_cost, best = costs.reshape(num_candidates, -1).min(dim=0)
        better = best_cost < self.cost[pixels]
        chosen = torch.arange(len(pixels), device=self.device)[better]
        winners = pixels[better]
        self.depth[winners] = depth[best[better], chosen]
        self.normal[winners] = normal[best[better], chosen]
        self.cost[winners] = best_cost[better]

    def _neighbour_planes(self, pixels: torch.Tensor):
        """The planes of 8 neighbours carried to the pixels' rays: depth [8, n], normal [8, n, 3]."""
        rows, columns = self.rows[pixels], self.columns[pixels]
        sources = []
        first_far = 3 if self.options.separate_near else 1
        for step_row, step_column in DIRECTIONS:
            if self.options.separate_near:
                sources.append(self._neighbour(rows, columns, step_row, step_column, (1,)))
            sources.append(self._neighbour(rows, columns, step_row, step_column, range(first_far, self.options.far_distance + 1, 2)))
        neighbours = torch.stack(sources)  # [8, n] flat pixel indices, -1 outside
        inside = neighbours >= 0
        neighbours = neighbours.clamp(min=0)
        normal = self.normal[neighbours]  # [8, n, 3]
        plane = self.depth[neighbours] * (normal * self.rays[neighbours]).sum(dim=2)  # [8, n]: n . X of the neighbour
        facing = (normal * self.rays[pixels][None]).sum(dim=2)  # [8, n]
        depth = torch.where(inside & (self.depth[neighbours] > 0), plane / facing, torch.full_like(plane, float("nan")))
        return depth, normal

    def _neighbour(self, rows, columns, step_row: int, step_column: int, distances) -> torch.Tensor:
        """Flat index [n] of the lowest-cost pixel among those `distances` steps away, -1 if none."""
        best_index = torch.full_like(rows, -1)
        best_cost = torch.full(rows.shape, float("inf"), device=self.device)
        for distance in distances:
            row, column = rows + distance * step_row, columns + distance * step_column
            inside = (row >= 0) & (row < self.height) & (column >= 0) & (column < self.width)
            index = torch.where(inside, row * self.width + column, torch.zeros_like(row))
            cost = torch.where(inside, self.cost[index], torch.full_like(best_cost, float("inf")))
            better = cost < best_cost
            best_index = torch.where(better, index, best_index)
            best_cost = torch.where(better, cost, best_cost)
        return best_index

    def _refinements(self, pixels: torch.Tensor, scale: float):
        """Depth [4, n] and normal [4, n, 3]: depth perturbed, normal perturbed, both, random."""
        depth, normal = self.depth[pixels], self.normal[pixels]
        noise = torch.rand(len(pixels), generator=self.generator, device=self.device) * 2 - 1
        perturbed_depth = depth * (1 + self.options.depth_perturbation * scale * noise)
        tilt = torch.randn(len(pixels), 3, generator=self.generator, device=self.device)
        perturbed_normal = self._facing(pixels, normal + self.options.normal_perturbation * scale * tilt)
        random_depth, random_normal = self._random_depths(len(pixels)), self._random_normals(pixels)
        return (torch.stack([perturbed_depth, depth, perturbed_depth, random_depth]),
                torch.stack([normal, perturbed_normal, perturbed_normal, random_normal]))

    def _random_depths(self, count: int) -> torch.Tensor:
        """Uniform in inverse depth over the range (every disparity alike)."""
        uniform = torch.rand(count, generator=self.generator, device=self.device)
        return 1.0 / (1.0 / self.depth_max + uniform * (1.0 / self.depth_min - 1.0 / self.depth_max))

    def _random_normals(self, pixels: torch.Tensor) -> torch.Tensor:
        return self._facing(pixels, torch.randn(len(pixels), 3, generator=self.generator, device=self.device))

    def _facing(self, pixels: torch.Tensor, vectors: torch.Tensor) -> torch.Tensor:
        """Unit vectors [n, 3] flipped, where needed, to face the camera along the pixels' rays."""
        vectors = vectors / vectors.norm(dim=1, keepdim=True).clamp(min=1e-12)
        flip = (vectors * self.rays[pixels]).sum(dim=1) > 0
        return torch.where(flip[:, None], -vectors, vectors)
