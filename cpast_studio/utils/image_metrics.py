"""PSNR and SSIM between a rendering and a photo, with masked (invalid) pixels excluded.

Images are float tensors [height, width, channels] in [0, 1]; `valid` is an optional bool mask
[height, width] (True = the pixel counts).

SSIM is the standard one (Wang et al. 2004): an 11 x 11 Gaussian window with sigma 1.5,
C1 = 0.01^2, C2 = 0.03^2, population (co)variances, computed per channel and averaged over the
pixels whose window lies inside the image (5 pixels from each border are left out, as MATLAB's
'valid' filtering and skimage's crop do). Without a mask it equals
`skimage.metrics.structural_similarity(..., gaussian_weights=True, sigma=1.5,
use_sample_covariance=False, data_range=1.0, channel_axis=-1)`.

With a mask, the local means and (co)variances are weighted by the window AND the mask
(normalized convolution), so masked pixels take no part in any window, and the mean is over the
valid pixels of the SSIM map: whatever is under the mask does not change the score.
"""

from __future__ import annotations

from typing import Optional

import torch
from torch import Tensor

SSIM_WINDOW_SIZE = 11
SSIM_SIGMA = 1.5
SSIM_C1 = 0.01**2
SSIM_C2 = 0.03**2


def _valid_mask(image: Tensor, valid: Optional[Tensor]) -> Tensor:  # -> bool [h, w]
    if valid is None:
        return torch.ones(image.shape[:2], dtype=torch.bool, device=image.device)
    if valid.shape != image.shape[:2]:
        raise ValueError(f"valid mask {tuple(valid.shape)} does not match the image {tuple(image.shape)}")
    return valid.to(device=image.device, dtype=torch.bool)


def _check_images(rendered: Tensor, target: Tensor) -> None:
    if rendered.shape != target.shape or rendered.ndim != 3:
        raise ValueError(f"images must both be [h, w, c]; got {tuple(rendered.shape)} and {tuple(target.shape)}")


def psnr(rendered: Tensor, target: Tensor, valid: Optional[Tensor] = None) -> Tensor:
    """Peak signal-to-noise ratio (dB, peak 1) over the valid pixels and all channels: []."""
    _check_images(rendered, target)
    squared_errors = (rendered.double() - target.double()) ** 2  # [h, w, c]
    if valid is None:  # the training metric: no mask, so nothing to read back from the device
        mse = squared_errors.mean()
    else:
        mask = _valid_mask(rendered, valid)
        if not mask.any():
            raise ValueError("no valid pixels to compare")
        mse = squared_errors[mask].mean()
    return (-10.0 * torch.log10(mse.clamp(min=1e-10))).float()


def gaussian_window(size: int = SSIM_WINDOW_SIZE, sigma: float = SSIM_SIGMA) -> Tensor:  # [size, size], sums to 1
    offsets = torch.arange(size, dtype=torch.float64) - (size - 1) / 2
    profile = torch.exp(-(offsets**2) / (2 * sigma**2))
    profile = profile / profile.sum()
    return profile[:, None] * profile[None, :]


def _window_sums(images: Tensor, window: Tensor) -> Tensor:
    """Window-weighted sums at every position where the window fits: [n, 1, h, w] ->
    [n, 1, h - size + 1, w - size + 1]."""
    return torch.nn.functional.conv2d(images, window[None, None])


def ssim_map(rendered: Tensor, target: Tensor, valid: Optional[Tensor] = None) -> Tensor:
    """SSIM of each channel at each window position: [c, h - 10, w - 10] (float64)."""
    _check_images(rendered, target)
    size = SSIM_WINDOW_SIZE
    if min(rendered.shape[:2]) < size:
        raise ValueError(f"images of {tuple(rendered.shape[:2])} pixels are smaller than the {size} x {size} SSIM window")
    mask = _valid_mask(rendered, valid).double()[None, None]  # [1, 1, h, w]
    x = rendered.double().permute(2, 0, 1)[:, None] * mask  # [c, 1, h, w], zero under the mask
    y = target.double().permute(2, 0, 1)[:, None] * mask
    window = gaussian_window().to(rendered.device)
    weight = _window_sums(mask, window).clamp(min=1e-12)  # [1, 1, h', w']: valid share of each window

    def local_mean(values: Tensor) -> Tensor:  # [c, 1, h, w] -> [c, 1, h', w']
        return _window_sums(values, window) / weight

    mean_x, mean_y = local_mean(x), local_mean(y)
    variance_x = local_mean(x * x) - mean_x**2
    variance_y = local_mean(y * y) - mean_y**2
    covariance = local_mean(x * y) - mean_x * mean_y
    numerator = (2 * mean_x * mean_y + SSIM_C1) * (2 * covariance + SSIM_C2)
    denominator = (mean_x**2 + mean_y**2 + SSIM_C1) * (variance_x + variance_y + SSIM_C2)
    return (numerator / denominator)[:, 0]


def ssim(rendered: Tensor, target: Tensor, valid: Optional[Tensor] = None) -> Tensor:
    """Mean SSIM over the channels and the valid pixels at least 5 pixels from the border: []."""
    values = ssim_map(rendered, target, valid)  # [c, h', w']
    border = (SSIM_WINDOW_SIZE - 1) // 2
    mask = _valid_mask(rendered, valid)[border:-border, border:-border]  # [h', w']
    if not mask.any():
        raise ValueError("no valid pixels away from the border to compute SSIM on")
    return values[:, mask].mean().float()
