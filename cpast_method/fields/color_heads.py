"""Output heads of the color MLP: raw outputs [n, 3] -> rgb [n, 3] in [0, 1]."""

from __future__ import annotations

import torch
from torch import Tensor, nn

from cpast_studio.utils.colors import LUMINANCE_WEIGHTS


class RGBHead(nn.Module):
    """Sigmoid per channel (NeuS, NeuS-W)."""

    def forward(self, raw: Tensor) -> Tensor:
        return torch.sigmoid(raw)


class LuminanceChromaHead(nn.Module):
    """rgb = Y (1 + a u + b v), with u and v orthogonal to the luminance weights.

    A gray photo constrains only the luminance of a rendered color (the paper's color appearance
    embedding loss). With per-channel sigmoids its gradient moves green 3.4x more than red and 10x
    more than blue, so gray photos alone tint surfaces green or magenta. Here luminance(rgb) = Y
    exactly, so gray photos train Y only and the chroma (a, b) is learned from the color photos
    alone; it starts at zero, i.e. gray where no color photo says otherwise.

    The chroma scales with Y, as an albedo's color does under light: hue and saturation stay the
    same at any exposure or shading. The photos' exposures differ and the mesh is colored at the
    average embedding's luminance, so an offset added to Y fits no photo and comes out pale on
    the mesh (measured: docs/color.md).
    """

    def __init__(self):
        super().__init__()
        weights = torch.tensor(LUMINANCE_WEIGHTS)
        u = torch.linalg.cross(weights, torch.tensor([0.0, 0.0, 1.0]))
        u = u / u.norm()
        v = torch.linalg.cross(weights / weights.norm(), u)
        self.register_buffer("chroma_basis", torch.stack([u, v]), persistent=False)  # [2, 3], rows orthogonal to weights

    def forward(self, raw: Tensor) -> Tensor:
        luminance = torch.sigmoid(raw[:, :1])  # [n, 1]
        rgb = luminance * (1.0 + raw[:, 1:] @ self.chroma_basis)  # luminance(1 + a u + b v) = 1
        return rgb.clamp(0.0, 1.0)
