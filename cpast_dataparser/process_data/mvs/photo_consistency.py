"""The matching cost of plane hypotheses at reference pixels, against the source photos.

A hypothesis at pixel p is a depth d and a normal n (camera frame, towards the camera): the
plane through X = d K^-1 p with normal n. It maps the reference photo to each source photo by
the homography H_s = A_s + b_s m^T / (n . X), with A_s = K_s R K^-1, b_s = K_s t (R, t: reference
camera -> source camera) and m = K^-T n. The window around p (offsets o, `window_step` apart up
to `window_radius`) is sampled in the source at H_s p plus the homography's Jacobian at p times o
(exact to a small fraction of a pixel over a window). The cost in one source is 1 - NCC over the
window with COLMAP's bilateral weights (reference pixels like the center one, and near it,
weigh more). A source where the window leaves the photo or touches a masked pixel gets the
largest cost, 2 (such pixels are NaN in the sources' canvas, and NaN spreads through the sums).
With the sources' depth maps (COLMAP's geometric consistency), the forward-backward
reprojection error in pixels, capped, is added with a weight. The cost of a hypothesis is the
mean over its `num_best_views` best sources (occlusions and wrong views are left out, as in
Gipuma).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Optional

import numpy as np
import torch
import torch.nn.functional as F

from cpast_dataparser.process_data.mvs.views import ViewImage

MAX_COST = 2.0
"""1 - NCC lies in [0, 2]; an unusable source counts as the worst match."""
MIN_VARIANCE = 1e-5
"""COLMAP's: a window whose weighted variance is below this (intensities in [0, 1]) is flat."""
MAX_SAMPLES_PER_BATCH = 2_000_000
"""Source samples (sources x pixels x window) per batch: bounds memory (~100 MB of temporaries)."""


@dataclass
class CostOptions:
    window_radius: int
    window_step: int
    sigma_color: float
    num_best_views: int
    geometric_weight: float
    geometric_max_error: float


@dataclass
class ViewCosts:
    """Per source and hypothesis."""

    cost: torch.Tensor  # [num_sources, n]: photometric (+ the geometric term)
    photometric: torch.Tensor  # [num_sources, n]: 1 - NCC, MAX_COST where unusable
    reprojection_error: Optional[torch.Tensor]  # [num_sources, n] pixels, inf where the source has no depth; None without depth maps


class PhotoConsistency:
    """Costs of hypotheses at pixels of one reference photo against its sources."""

    def __init__(self, reference: ViewImage, sources: List[ViewImage], options: CostOptions,
                 source_depths: Optional[List[torch.Tensor]] = None):
        self.options = options
        self.device = reference.gray.device
        self.height, self.width = reference.gray.shape
        intrinsics = reference.view.intrinsics
        self.fx, self.fy, self.cx, self.cy = (float(intrinsics[i, j]) for i, j in ((0, 0), (1, 1), (0, 2), (1, 2)))
        self._set_window(reference, options)
        self._set_geometry(reference, sources)
        self.source_pixels = self._canvas([source.gray.masked_fill(~source.valid, float("nan")) for source in sources], float("nan"))
        self.source_depths = None if source_depths is None else self._canvas(source_depths, 0.0)

    def _set_window(self, reference: ViewImage, options: CostOptions) -> None:
        """Window offsets [2, S] (x, y), their spatial weights [S], the reference windows' weights."""
        radius = options.window_radius
        steps = torch.arange(-radius, radius + 1, options.window_step, device=self.device)
        offset_y, offset_x = (grid.reshape(-1) for grid in torch.meshgrid(steps, steps, indexing="ij"))
        self.offsets = torch.stack([offset_x, offset_y]).float()  # [2, S]
        sigma_spatial = float(radius)  # COLMAP's default: the window radius
        self.spatial_weight = torch.exp(-(self.offsets ** 2).sum(dim=0) / (2 * sigma_spatial ** 2))  # [S]
        self.offset_flat = offset_y * (self.width + 2 * radius) + offset_x  # [S] in the padded reference photo
        self._set_window_weights(reference.gray)

    def _set_geometry(self, reference: ViewImage, sources: List[ViewImage]) -> None:
        """A [K, 3, 3] and b [K, 3] per source, and what maps a source pixel with a depth back."""
        reference_pose, reference_intrinsics = reference.view.cam_from_world, reference.view.intrinsics
        matrices, translations, back_matrices, back_translations, centers = [], [], [], [], []
        for source in sources:
            pose = source.view.cam_from_world
            rotation = pose[:, :3] @ reference_pose[:, :3].T  # reference camera -> source camera
            translation = pose[:, 3] - rotation @ reference_pose[:, 3]
            matrices.append(source.view.intrinsics @ rotation @ np.linalg.inv(reference_intrinsics))
            translations.append(source.view.intrinsics @ translation)
            back_matrices.append(reference_intrinsics @ rotation.T @ np.linalg.inv(source.view.intrinsics))
            back_translations.append(-reference_intrinsics @ rotation.T @ translation)
            centers.append(-rotation.T @ translation)

        def tensor(values):
            return torch.as_tensor(np.stack(values), dtype=torch.float32, device=self.device)

        self.matrices, self.translations = tensor(matrices), tensor(translations)  # [K, 3, 3], [K, 3]
        self.back_matrices, self.back_translations = tensor(back_matrices), tensor(back_translations)  # source pixel * depth -> reference
        self.source_centers = tensor(centers)  # [K, 3], reference camera frame

    def _canvas(self, images: List[torch.Tensor], fill: float) -> torch.Tensor:
        """[K, 1, H + 2, W + 2]: the images at (1, 1) of one canvas, `fill` around them."""
        height = max(image.shape[0] for image in images) + 2
        width = max(image.shape[1] for image in images) + 2
        self.canvas_scale = torch.tensor([2.0 / width, 2.0 / height], device=self.device)  # pixel -> grid_sample's [-1, 1]
        canvas = torch.full((len(images), 1, height, width), fill, device=self.device)
        for k, image in enumerate(images):
            canvas[k, 0, 1:image.shape[0] + 1, 1:image.shape[1] + 1] = image
        return canvas

    @property
    def num_sources(self) -> int:
        return self.matrices.shape[0]

    def cost(self, pixels: torch.Tensor, depth: torch.Tensor, normal: torch.Tensor) -> torch.Tensor:
        """Cost [n] of hypotheses (depth [n], normal [n, 3]) at flat pixel indices [n]."""
        return self.aggregate(self.view_costs(pixels, depth, normal).cost)

    def aggregate(self, view_cost: torch.Tensor) -> torch.Tensor:  # [K, n] -> [n]
        best = min(self.options.num_best_views, view_cost.shape[0])
        return torch.topk(view_cost, best, dim=0, largest=False).values.mean(dim=0)

    def view_costs(self, pixels: torch.Tensor, depth: torch.Tensor, normal: torch.Tensor) -> ViewCosts:
        """Per-source costs of hypotheses, in batches of bounded size."""
        if len(pixels) == 0:  # no hypothesis left to score (every pixel of the round settled or out of range)
            empty = torch.zeros((self.num_sources, 0), device=self.device)
            return ViewCosts(empty, empty, None if self.source_depths is None else empty)
        batch = max(1, MAX_SAMPLES_PER_BATCH // (self.num_sources * self.offsets.shape[1]))
        parts = [self._view_costs(pixels[i:i + batch], depth[i:i + batch], normal[i:i + batch])
                 for i in range(0, len(pixels), batch)]
        cost, photometric = (torch.cat([getattr(part, name) for part in parts], dim=1) for name in ("cost", "photometric"))
        errors = None if self.source_depths is None else torch.cat([part.reprojection_error for part in parts], dim=1)
        return ViewCosts(cost, photometric, errors)

    def pixel_coordinates(self, pixels: torch.Tensor) -> torch.Tensor:
        """(u, v, 1) [n, 3] of flat pixel indices [n]: pixel centers at +0.5, COLMAP's."""
        u = (pixels % self.width).float() + 0.5
        v = torch.div(pixels, self.width, rounding_mode="floor").float() + 0.5
        return torch.stack([u, v, torch.ones_like(u)], dim=1)

    def rays(self, pixels: torch.Tensor) -> torch.Tensor:
        """K^-1 p [n, 3] (z = 1) at flat pixel indices [n]."""
        u, v, ones = self.pixel_coordinates(pixels).unbind(dim=1)
        return torch.stack([(u - self.cx) / self.fx, (v - self.cy) / self.fy, ones], dim=1)

    def _view_costs(self, pixels: torch.Tensor, depth: torch.Tensor, normal: torch.Tensor) -> ViewCosts:
        pixel = self.pixel_coordinates(pixels)  # [n, 3]
        plane_distance = depth * (normal * self.rays(pixels)).sum(dim=1)  # [n]: n . X (< 0: the normal faces the camera)
        slope = torch.stack([normal[:, 0] / self.fx, normal[:, 1] / self.fy], dim=1) / plane_distance[:, None]  # [n, 2]: m_x, m_y / (n . X)
        mapped = torch.matmul(pixel, self.matrices.transpose(1, 2)) + self.translations[:, None, :] / depth[None, :, None]  # [K, n, 3]: H p
        derivatives = self.matrices[:, None, :, :2] + self.translations[:, None, :, None] * slope[None, :, None, :]  # [K, n, 3, 2]: dH p / do
        z = mapped[..., 2:3]  # [K, n, 1]
        in_front = z[..., 0] > 1e-6  # [K, n]
        xy = mapped[..., :2] / z  # [K, n, 2] source pixel of p
        jacobian = (derivatives[..., :2, :] - xy[..., None] * derivatives[..., 2:3, :]) / z[..., None]  # [K, n, 2, 2]
        jacobian = (jacobian * self.canvas_scale[:, None]).permute(2, 0, 1, 3)  # [2 (grid), K, n, 2 (offset)], grid_sample's units
        center = ((xy + 1.0) * self.canvas_scale - 1.0).permute(2, 0, 1)[..., None]  # [2, K, n, 1]
        grid = (center + jacobian[..., 0:1] * self.offsets[0] + jacobian[..., 1:2] * self.offsets[1]).permute(1, 2, 3, 0)  # [K, n, S, 2]
        # outside the canvas, "border" samples its edge: the NaN frame around the photos
        samples = F.grid_sample(self.source_pixels, grid, mode="bilinear", padding_mode="border", align_corners=False)[:, 0]  # [K, n, S]
        photometric = self._one_minus_ncc(pixels, samples, in_front)  # [K, n]
        if self.source_depths is None:
            return ViewCosts(photometric, photometric, None)
        error = self._reprojection_error(xy, in_front, pixel)  # [K, n]
        cost = photometric + self.options.geometric_weight * error.clamp(max=self.options.geometric_max_error)
        return ViewCosts(cost, photometric, error)

    def _one_minus_ncc(self, pixels: torch.Tensor, source: torch.Tensor, usable: torch.Tensor) -> torch.Tensor:
        """1 - bilateral-weighted NCC [K, n] of the reference windows and source samples [K, n, S]."""
        weight, template = self.window_weights[:, pixels]  # [n, S] each
        weighted = source * weight  # [K, n, S]
        source_mean = weighted.sum(dim=2)  # [K, n]
        covariance = (source * template).sum(dim=2)  # cov / sigma_reference
        source_variance = (weighted * source).sum(dim=2) - source_mean ** 2
        ncc = covariance / source_variance.clamp(min=MIN_VARIANCE).sqrt()
        usable = usable & torch.isfinite(ncc) & (source_variance >= MIN_VARIANCE) & self.textured[pixels][None]
        return torch.where(usable, (1.0 - ncc).clamp(0.0, MAX_COST), torch.full_like(ncc, MAX_COST))

    def _set_window_weights(self, gray: torch.Tensor) -> None:
        """Per reference pixel, COLMAP's bilateral weights w [S] (normalized) and the template
        w (r - mean) / sigma [S] of its window r, as window_weights [2, H * W, S], and whether the
        window is textured (its weighted variance at least MIN_VARIANCE)."""
        radius = self.options.window_radius
        padded = F.pad(gray[None, None], (radius,) * 4, mode="replicate").reshape(-1)
        rows, columns = torch.meshgrid(torch.arange(self.height, device=self.device), torch.arange(self.width, device=self.device), indexing="ij")
        centers = ((rows + radius) * (self.width + 2 * radius) + columns + radius).reshape(-1)  # [H * W] in the padded photo
        reference = padded[centers[:, None] + self.offset_flat[None, :]]  # [H * W, S]
        weight = self.spatial_weight * torch.exp(-(reference - padded[centers][:, None]) ** 2 / (2 * self.options.sigma_color ** 2))
        weight = weight / weight.sum(dim=1, keepdim=True)
        mean = (weight * reference).sum(dim=1, keepdim=True)
        variance = (weight * (reference - mean) ** 2).sum(dim=1)  # [H * W]
        template = weight * (reference - mean) / variance.clamp(min=MIN_VARIANCE).sqrt()[:, None]
        self.window_weights = torch.stack([weight, template])  # [2, H * W, S]
        self.textured = variance >= MIN_VARIANCE

    def _reprojection_error(self, source_xy: torch.Tensor, in_front: torch.Tensor, pixel: torch.Tensor) -> torch.Tensor:
        """Pixels [K, n] between p and p mapped to the source (source_xy [K, n, 2]), lifted with
        the source's depth there and projected back; inf where the source has no depth."""
        grid = ((source_xy + 1.0) * self.canvas_scale - 1.0)[:, :, None, :]  # [K, n, 1, 2]
        source_depth = F.grid_sample(self.source_depths, grid, mode="nearest", padding_mode="zeros", align_corners=False)[:, 0, :, 0]
        lifted = torch.cat([source_xy, torch.ones_like(source_xy[..., :1])], dim=-1) * source_depth[..., None]  # [K, n, 3]
        back = torch.matmul(lifted, self.back_matrices.transpose(1, 2)) + self.back_translations[:, None, :]
        error = (back[..., :2] / back[..., 2:3].clamp(min=1e-6) - pixel[None, :, :2]).norm(dim=-1)
        known = (source_depth > 0) & (back[..., 2] > 1e-6) & in_front
        return torch.where(known, error, torch.full_like(error, float("inf")))
