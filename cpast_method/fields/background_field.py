"""NeRF++ background: a small NeRF over the inverted sphere, for everything outside the scene
sphere (sky, distant buildings)."""

from __future__ import annotations

from typing import Tuple

import torch
from torch import Tensor, nn

from cpast_studio.field_components.encodings import FrequencyEncoding


class BackgroundField(nn.Module):
    """(x outside the unit sphere, direction, appearance) -> (density, rgb)."""

    def __init__(self, appearance_dim: int, num_layers: int = 4, hidden_dim: int = 128, position_frequencies: int = 10, direction_frequencies: int = 4):
        super().__init__()
        self.position_encoding = FrequencyEncoding(4, position_frequencies, include_input=True)
        self.direction_encoding = FrequencyEncoding(3, direction_frequencies, include_input=True)
        layers = []
        in_dim = self.position_encoding.out_dim
        for _ in range(num_layers):
            layers += [nn.Linear(in_dim, hidden_dim), nn.ReLU()]
            in_dim = hidden_dim
        self.trunk = nn.Sequential(*layers)
        self.density_head = nn.Linear(hidden_dim, 1)
        self.color_head = nn.Sequential(
            nn.Linear(hidden_dim + self.direction_encoding.out_dim + appearance_dim, hidden_dim // 2),
            nn.ReLU(),
            nn.Linear(hidden_dim // 2, 3),
            nn.Sigmoid(),
        )

    def forward(self, positions: Tensor, directions: Tensor, appearance: Tensor) -> Tuple[Tensor, Tensor]:
        """positions [n, 3] with |x| >= 1 -> density [n, 1], rgb [n, 3]."""
        radius = positions.norm(dim=-1, keepdim=True).clamp(min=1.0)
        inverted = torch.cat([positions / radius, 1.0 / radius], dim=-1)  # NeRF++: (x/r, 1/r) lies in a ball
        hidden = self.trunk(self.position_encoding(inverted))
        density = nn.functional.softplus(self.density_head(hidden) - 1.0)
        rgb = self.color_head(torch.cat([hidden, self.direction_encoding(directions), appearance], dim=-1))
        return density, rgb


def background_distances(fars: Tensor, num_samples: int, perturb: bool) -> Tensor:
    """Distances beyond the sphere, uniform in inverse distance up to infinity (NeRF++):
    fars [num_rays, 1] -> [num_rays, num_samples + 1] interval edges."""
    inverse = torch.linspace(1.0, 0.0, num_samples + 1, device=fars.device)[None, :].expand(fars.shape[0], -1)
    if perturb:
        jitter = (torch.rand_like(inverse[:, 1:-1]) - 0.5) / num_samples
        inverse = torch.cat([inverse[:, :1], inverse[:, 1:-1] + jitter, inverse[:, -1:]], dim=-1)
    inverse = inverse.clamp(min=1e-3)  # the last edge stands for infinity
    return fars / inverse
