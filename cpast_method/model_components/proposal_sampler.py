"""Proposal sampling (mip-NeRF 360, nerfacto; SDFStudio's neus-facto): small density fields
propose where the surface is, so the SDF is evaluated only at a few samples per ray.

The proposal weights are trained by the interlevel loss to bound the final (NeuS) weights
from above, so their samples always cover what the SDF renders.
"""

from __future__ import annotations

from typing import List, Sequence, Tuple

import torch
from torch import Tensor, nn

from cpast_method.model_components.neus_rendering import weights_from_alphas
from cpast_method.model_components.neus_sampler import sample_pdf
from cpast_studio.field_components.encodings import HashEncoding

ProposalLevel = Tuple[Tensor, Tensor]  # interval edges [num_rays, k + 1], weights [num_rays, k]


class ProposalDensityField(nn.Module):
    """A coarse density field: a small hash grid and a one-hidden-layer MLP."""

    def __init__(self, num_levels: int = 5, max_resolution: int = 128, log2_hashmap_size: int = 15, hidden_dim: int = 16):
        super().__init__()
        self.encoding = HashEncoding(num_levels, 2, log2_hashmap_size, base_resolution=16, max_resolution=max_resolution)
        self.mlp = nn.Sequential(nn.Linear(self.encoding.out_dim, hidden_dim), nn.ReLU(), nn.Linear(hidden_dim, 1))

    def forward(self, positions: Tensor) -> Tensor:  # [n, 3] -> density [n, 1]
        return nn.functional.softplus(self.mlp(self.encoding(positions)) - 1.0)


class ProposalSampler(nn.Module):
    """Uniform bins, re-sampled through each proposal field in turn: [r, 1] nears/fars ->
    final interval edges [r, num_samples + 1] and each proposal level's (edges, weights)."""

    def __init__(self, num_proposal_samples: Sequence[int] = (64, 32), num_samples: int = 32):
        super().__init__()
        self.num_proposal_samples = list(num_proposal_samples)
        self.num_samples = num_samples
        self.fields = nn.ModuleList(ProposalDensityField() for _ in self.num_proposal_samples)

    def forward(self, origins: Tensor, directions: Tensor, nears: Tensor, fars: Tensor, perturb: bool) -> Tuple[Tensor, List[ProposalLevel]]:
        steps = torch.linspace(0.0, 1.0, self.num_proposal_samples[0] + 1, device=origins.device)
        edges = nears + (fars - nears) * steps  # [r, k + 1]
        if perturb:
            spacing = (fars - nears) / self.num_proposal_samples[0]
            edges = torch.cat([edges[:, :1], edges[:, 1:-1] + (torch.rand_like(edges[:, 1:-1]) - 0.5) * spacing, edges[:, -1:]], -1)
        levels: List[ProposalLevel] = []
        next_counts = self.num_proposal_samples[1:] + [self.num_samples]
        for field, next_count in zip(self.fields, next_counts):
            middles = 0.5 * (edges[:, 1:] + edges[:, :-1])
            positions = origins[:, None, :] + directions[:, None, :] * middles[..., None]
            density = field(positions.reshape(-1, 3)).reshape(middles.shape)
            alphas = 1.0 - torch.exp(-density * (edges[:, 1:] - edges[:, :-1]))
            weights = weights_from_alphas(alphas[..., None])[..., 0]
            levels.append((edges, weights))
            new_edges = sample_pdf(edges.detach(), weights.detach(), next_count + 1)
            edges = torch.sort(torch.cat([new_edges[:, 1:-1], nears, fars], -1), dim=-1).values  # keep the ray ends
        return edges.detach(), levels


def _weight_upper_envelope(edges: Tensor, proposal_edges: Tensor, proposal_weights: Tensor) -> Tensor:
    """Sum of the proposal weights over the proposal intervals that overlap each interval of
    `edges`: [r, k + 1], [r, j + 1], [r, j] -> [r, k] (mip-NeRF 360's `outer`)."""
    cumulative = torch.cat([torch.zeros_like(proposal_weights[:, :1]), torch.cumsum(proposal_weights, -1)], -1)
    starts, ends = edges[:, :-1].contiguous(), edges[:, 1:].contiguous()
    last = proposal_weights.shape[-1] - 1
    first_overlap = (torch.searchsorted(proposal_edges[:, :-1].contiguous(), starts, right=True) - 1).clamp(0, last)
    last_overlap = torch.searchsorted(proposal_edges[:, 1:].contiguous(), ends, right=True).clamp(0, last)
    return cumulative[:, 1:].gather(1, last_overlap) - cumulative[:, :-1].gather(1, first_overlap)


def interlevel_loss(final_edges: Tensor, final_weights: Tensor, levels: List[ProposalLevel]) -> Tensor:
    """mip-NeRF 360's eq. 13: penalize final weights [r, k] not covered by each proposal."""
    final_weights = final_weights.detach()
    loss = torch.zeros((), device=final_weights.device)
    for proposal_edges, proposal_weights in levels:
        envelope = _weight_upper_envelope(final_edges, proposal_edges, proposal_weights)
        loss = loss + (torch.relu(final_weights - envelope) ** 2 / (final_weights + 1e-7)).mean()
    return loss
