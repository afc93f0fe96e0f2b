"""NeuS's unbiased, occlusion-aware weights from SDF values (Wang et al. 2021, eq. 13)."""

from __future__ import annotations

import torch
from torch import Tensor


def neus_alphas(
    sdf: Tensor,  # [num_rays, num_samples, 1] at interval midpoints
    gradients: Tensor,  # [num_rays, num_samples, 3]
    directions: Tensor,  # [num_rays, num_samples, 3]
    deltas: Tensor,  # [num_rays, num_samples, 1]
    inverse_deviation: Tensor,  # [] NeuS's s
    cos_anneal_ratio: float = 1.0,
) -> Tensor:  # [num_rays, num_samples, 1]
    """Discrete opacity of each interval from the SDF at its midpoint, extrapolated to both ends."""
    true_cos = (directions * gradients).sum(dim=-1, keepdim=True)
    # Early in training the cosine is relaxed so that back faces still get gradients (NeuS).
    iter_cos = -(
        torch.relu(-true_cos * 0.5 + 0.5) * (1.0 - cos_anneal_ratio) + torch.relu(-true_cos) * cos_anneal_ratio
    )
    sdf_at_start = sdf - iter_cos * deltas * 0.5
    sdf_at_end = sdf + iter_cos * deltas * 0.5
    cdf_start = torch.sigmoid(sdf_at_start * inverse_deviation)
    cdf_end = torch.sigmoid(sdf_at_end * inverse_deviation)
    return ((cdf_start - cdf_end + 1e-5) / (cdf_start + 1e-5)).clamp(0.0, 1.0)


def weights_from_alphas(alphas: Tensor) -> Tensor:  # [num_rays, num_samples, 1] -> same
    """w_i = alpha_i * prod_{j<i} (1 - alpha_j)."""
    transmittance = torch.cumprod(torch.cat([torch.ones_like(alphas[:, :1]), 1.0 - alphas + 1e-7], dim=1), dim=1)
    return alphas * transmittance[:, :-1]


def sdf_interval_alphas(z_vals: Tensor, sdf: Tensor, inverse_deviation: float) -> Tensor:
    """Opacity of the intervals between consecutive samples from SDF at both ends, without normals
    (NeuS's up-sampling): [num_rays, num_samples] -> [num_rays, num_samples - 1]."""
    prev_sdf, next_sdf = sdf[:, :-1], sdf[:, 1:]
    prev_z, next_z = z_vals[:, :-1], z_vals[:, 1:]
    mid_sdf = 0.5 * (prev_sdf + next_sdf)
    cos_val = (next_sdf - prev_sdf) / (next_z - prev_z + 1e-5)
    # The smaller slope of this and the previous interval is more robust near surfaces.
    prev_cos = torch.cat([torch.zeros_like(cos_val[:, :1]), cos_val[:, :-1]], dim=-1)
    cos_val = torch.minimum(cos_val, prev_cos).clamp(-1e3, 0.0)
    dist = next_z - prev_z
    prev_estimate = mid_sdf - cos_val * dist * 0.5
    next_estimate = mid_sdf + cos_val * dist * 0.5
    prev_cdf = torch.sigmoid(prev_estimate * inverse_deviation)
    next_cdf = torch.sigmoid(next_estimate * inverse_deviation)
    return (prev_cdf - next_cdf + 1e-5) / (prev_cdf + 1e-5)
