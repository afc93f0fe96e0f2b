"""PSNR and SSIM with masks: known values, agreement with skimage, monotonic in noise, masks."""

import math

import numpy as np
import pytest
import torch
from skimage.metrics import structural_similarity

from cpast_studio.utils.image_metrics import gaussian_window, psnr, ssim


def smooth_image(height=40, width=48, channels=3, seed=0):
    """A photo-like image: smooth gradients and blobs in [0, 1], float32 [h, w, c]."""
    generator = torch.Generator().manual_seed(seed)
    ys, xs = torch.meshgrid(torch.linspace(0, 1, height), torch.linspace(0, 1, width), indexing="ij")
    phases = torch.rand(channels, generator=generator) * 6.0
    layers = [0.5 + 0.4 * torch.sin(6.0 * xs + 4.0 * ys + phase) * torch.cos(3.0 * ys - phase) for phase in phases]
    return torch.stack(layers, dim=-1).clamp(0, 1)


def noisy(image, level, seed=1):
    generator = torch.Generator().manual_seed(seed)
    return (image + level * torch.randn(image.shape, generator=generator)).clamp(0, 1)


def test_identical_images_have_ssim_one_and_a_high_psnr():
    image = smooth_image()
    assert float(ssim(image, image)) == pytest.approx(1.0, abs=1e-6)
    assert float(psnr(image, image)) >= 99.0


def test_psnr_of_a_constant_offset_by_hand():
    target = torch.full((8, 8, 3), 0.5)
    rendered = target + 0.1  # mse = 0.01 -> 20 dB
    assert float(psnr(rendered, target)) == pytest.approx(20.0, abs=1e-4)


def test_ssim_of_constant_images_by_hand():
    # Constant images: no variance, so SSIM = (2 a b + C1) / (a^2 + b^2 + C1).
    a, b, c1 = 0.3, 0.5, 0.01**2
    expected = (2 * a * b + c1) / (a * a + b * b + c1)
    value = ssim(torch.full((12, 12, 1), a), torch.full((12, 12, 1), b))
    assert float(value) == pytest.approx(expected, abs=1e-6)


def test_gaussian_window_is_normalized_with_sigma_1_5():
    window = gaussian_window()
    assert window.shape == (11, 11) and float(window.sum()) == pytest.approx(1.0)
    assert float(window[5, 6] / window[5, 5]) == pytest.approx(math.exp(-1 / (2 * 1.5**2)))


@pytest.mark.parametrize("channels", [1, 3])
def test_ssim_matches_skimage_on_an_unmasked_image(channels):
    target = smooth_image(channels=channels)
    rendered = noisy(target, 0.08)
    expected = structural_similarity(
        rendered.numpy().astype(np.float64), target.numpy().astype(np.float64), gaussian_weights=True, sigma=1.5,
        use_sample_covariance=False, data_range=1.0, channel_axis=-1,
    )
    assert float(ssim(rendered, target)) == pytest.approx(expected, abs=1e-3)


def test_more_noise_lowers_both_scores():
    target = smooth_image()
    levels = [0.01, 0.03, 0.1, 0.3]
    psnrs = [float(psnr(noisy(target, level), target)) for level in levels]
    ssims = [float(ssim(noisy(target, level), target)) for level in levels]
    assert psnrs == sorted(psnrs, reverse=True) and len(set(psnrs)) == len(psnrs)
    assert ssims == sorted(ssims, reverse=True) and len(set(ssims)) == len(ssims)


def test_garbage_under_the_mask_does_not_change_the_scores():
    target = smooth_image()
    clean = noisy(target, 0.05)
    valid = torch.ones(target.shape[:2], dtype=torch.bool)
    valid[5:20, 10:30] = False  # a masked-out region (a tourist, a caption)
    generator = torch.Generator().manual_seed(7)
    garbage = torch.rand(target.shape, generator=generator)
    dirty_rendered = torch.where(valid[..., None], clean, garbage)
    dirty_target = torch.where(valid[..., None], target, 1.0 - garbage)
    assert float(psnr(dirty_rendered, dirty_target, valid)) == pytest.approx(float(psnr(clean, target, valid)), abs=1e-5)
    assert float(ssim(dirty_rendered, dirty_target, valid)) == pytest.approx(float(ssim(clean, target, valid)), abs=1e-6)
    # ... while without the mask the garbage does count.
    assert float(ssim(dirty_rendered, dirty_target)) < float(ssim(clean, target, valid)) - 0.05


def test_only_valid_pixels_count_for_psnr():
    target = torch.zeros(4, 4, 1)
    rendered = target.clone()
    rendered[0, 0] = 1.0  # one wrong pixel, masked out
    valid = torch.ones(4, 4, dtype=torch.bool)
    valid[0, 0] = False
    assert float(psnr(rendered, target, valid)) >= 99.0
    assert float(psnr(rendered, target)) == pytest.approx(10 * math.log10(16), abs=1e-4)


def test_bad_inputs_are_refused():
    image = smooth_image()
    with pytest.raises(ValueError):
        psnr(image, image[:, :-1])
    with pytest.raises(ValueError):
        psnr(image, image, torch.zeros(image.shape[:2], dtype=torch.bool))
    with pytest.raises(ValueError):
        ssim(image[:8, :8], image[:8, :8])
