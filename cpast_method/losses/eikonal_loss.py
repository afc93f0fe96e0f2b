"""Eikonal regularizer: an SDF has unit-length gradients (IGR, NeuS)."""

from torch import Tensor


def eikonal_loss(gradients: Tensor) -> Tensor:  # [n, 3] -> []
    return ((gradients.norm(dim=-1) - 1.0) ** 2).mean()
