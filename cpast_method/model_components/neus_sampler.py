"""NeuS's hierarchical sampling: uniform samples, then up-sampling where the SDF crosses zero."""

from __future__ import annotations

from typing import Callable

import torch
from torch import Tensor

from cpast_method.model_components.neus_rendering import sdf_interval_alphas, weights_from_alphas


def sample_pdf(bins: Tensor, weights: Tensor, num_samples: int) -> Tensor:
    """Deterministic inverse-CDF samples: bins [r, b + 1], weights [r, b] -> [r, num_samples]."""
    weights = weights + 1e-5
    pdf = weights / weights.sum(dim=-1, keepdim=True)
    cdf = torch.cat([torch.zeros_like(pdf[:, :1]), torch.cumsum(pdf, dim=-1)], dim=-1)  # [r, b + 1]
    u = torch.linspace(0.5 / num_samples, 1.0 - 0.5 / num_samples, num_samples, device=bins.device)
    return invert_cdf(bins, cdf, u.expand(cdf.shape[0], num_samples).contiguous())


def invert_cdf(bins: Tensor, cdf: Tensor, u: Tensor) -> Tensor:
    """Distances where the piecewise-linear CDF reaches u: bins [r, b + 1], cdf [r, b + 1] rising
    from 0 to 1, u [r, k] in [0, 1) -> [r, k]. No sample falls in a bin of zero mass."""
    above = torch.searchsorted(cdf, u, right=True).clamp(1, cdf.shape[-1] - 1)
    below = above - 1
    cdf_below, cdf_above = cdf.gather(1, below), cdf.gather(1, above)
    bins_below, bins_above = bins.gather(1, below), bins.gather(1, above)
    fraction = (u - cdf_below) / (cdf_above - cdf_below).clamp(min=1e-5)
    return bins_below + fraction * (bins_above - bins_below)


class NeuSSampler:
    """Uniform samples in [near, far], then `num_upsample_steps` rounds of importance samples
    drawn with a growing sharpness 64 * 2^i, as NeuS does (no gradients)."""

    def __init__(self, num_samples: int = 64, num_importance: int = 64, num_upsample_steps: int = 4, base_sharpness: float = 64.0):
        self.num_samples = num_samples
        self.num_importance = num_importance
        self.num_upsample_steps = num_upsample_steps
        self.base_sharpness = base_sharpness

    def uniform_distances(self, nears: Tensor, fars: Tensor, perturb: bool) -> Tensor:  # -> [num_rays, num_samples]
        """Evenly spaced distances from near to far, jittered by up to half a spacing when perturbed."""
        steps = torch.linspace(0.0, 1.0, self.num_samples, device=nears.device)
        z_vals = nears + (fars - nears) * steps
        if perturb:
            spacing = (fars - nears) / self.num_samples
            z_vals = z_vals + (torch.rand_like(z_vals) - 0.5) * spacing
        return z_vals

    @torch.no_grad()
    def upsample(self, origins: Tensor, directions: Tensor, z_vals: Tensor, sdf_fn: Callable[[Tensor], Tensor]) -> Tensor:
        """Adds the importance samples to sorted distances z_vals [num_rays, k] -> [num_rays, k + num_importance]."""
        if self.num_importance == 0 or self.num_upsample_steps == 0:
            return z_vals
        sdf = self._sdf_along(origins, directions, z_vals, sdf_fn)
        per_step = self.num_importance // self.num_upsample_steps
        for step in range(self.num_upsample_steps):
            alphas = sdf_interval_alphas(z_vals, sdf, self.base_sharpness * 2**step)
            weights = weights_from_alphas(alphas[..., None])[..., 0]
            new_z = sample_pdf(z_vals, weights, per_step)
            new_sdf = self._sdf_along(origins, directions, new_z, sdf_fn)
            z_vals, order = torch.sort(torch.cat([z_vals, new_z], dim=-1), dim=-1)
            sdf = torch.cat([sdf, new_sdf], dim=-1).gather(1, order)
        return z_vals

    @staticmethod
    def _sdf_along(origins, directions, z_vals, sdf_fn) -> Tensor:  # -> [num_rays, k]
        positions = origins[:, None, :] + directions[:, None, :] * z_vals[..., None]
        return sdf_fn(positions.reshape(-1, 3)).reshape(z_vals.shape)
