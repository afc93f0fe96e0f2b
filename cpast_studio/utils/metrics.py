"""Image metrics."""

import torch
from torch import Tensor


def psnr(rendered: Tensor, target: Tensor) -> Tensor:
    """Peak signal-to-noise ratio for images in [0, 1]."""
    mse = torch.mean((rendered - target) ** 2)
    return -10.0 * torch.log10(mse.clamp(min=1e-10))
