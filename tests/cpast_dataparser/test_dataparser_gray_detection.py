"""Gray / toned prints carry no scene color; color photos (even of gray stone) do."""

import numpy as np
import pytest

import synthetic_photos as photos
from cpast_dataparser.gray_detection import MAX_COLORED_FRACTION, color_statistics, is_gray_image


def test_single_channel_is_gray():
    assert is_gray_image(photos.gray_photo())


@pytest.mark.parametrize(
    "make",
    [
        lambda: np.repeat(photos.gray_photo()[:, :, None], 3, axis=2),  # gray stored as RGB
        photos.sepia_print,
        photos.sepia_filter,
        photos.cyanotype,
        photos.noisy_gray_jpeg,
        lambda: photos.noisy_gray_jpeg(seed=3, quality=35),
        lambda: photos.toned_print((0.22, 0.10, 0.12), (0.98, 0.93, 0.75)),  # albumen: hue drifts with tone
        lambda: photos.toned_print((0.10, 0.06, 0.09), (0.97, 0.96, 0.94)),  # selenium
    ],
    ids=["gray_rgb", "sepia_print", "sepia_matrix", "cyanotype", "noisy_jpeg", "noisy_jpeg_q35", "albumen", "selenium"],
)
def test_monochrome_prints_are_gray(make):
    image = make()
    assert image.ndim == 3
    assert is_gray_image(image), color_statistics(image)


def test_gray_stone_with_small_red_dome_is_color():
    image = photos.gray_building_red_dome()
    assert 0.04 < photos.dome_mask().mean() < 0.06
    statistics = color_statistics(image)
    assert not statistics.is_gray
    assert statistics.unexplained_chroma_fraction > 2 * MAX_COLORED_FRACTION  # a clear margin


def test_stone_under_blue_sky_is_color():
    assert not is_gray_image(photos.stone_under_blue_sky())


def test_two_hues_that_never_share_a_lightness_are_color():
    """Dark orange brick, bright blue sky: each lightness has one chroma, but two hues."""
    gray = photos.building_luminance()
    rgb = (0.5 * gray)[..., None] * np.array([1.5, 0.9, 0.6])
    rgb[:60] = (0.8 + 0.2 * gray[:60])[..., None] * np.array([0.75, 0.88, 1.1])
    statistics = color_statistics(photos.to_uint8(rgb))
    assert statistics.unexplained_chroma_fraction <= MAX_COLORED_FRACTION  # lightness explains it...
    assert not statistics.is_gray  # ...but the hue test does not


def test_a_large_color_photo_is_read_as_color():  # its speed: benchmarks, not a timed test
    image = np.random.default_rng(0).integers(0, 256, (3000, 4000, 3), dtype=np.uint8)
    assert not is_gray_image(image)


def color_chart_on_gray_print():
    """A gray print scanned with a color chart along its edge (8% of the frame)."""
    image = np.repeat(photos.gray_photo()[:, :, None], 3, axis=2)
    patches = np.array([[200, 40, 40], [40, 160, 60], [50, 60, 200], [230, 200, 40], [180, 60, 170]], np.uint8)
    for k, color in enumerate(patches):
        image[-20:, 20 + 40 * k : 56 + 40 * k] = color
    keep = np.ones(image.shape[:2], bool)
    keep[-20:] = False
    return image, keep


def test_masked_out_pixels_do_not_count():
    image, keep = color_chart_on_gray_print()
    assert not is_gray_image(image)
    assert is_gray_image(image, keep)
    half_size_keep = keep[::2, ::2]  # masks may come at another resolution
    assert is_gray_image(image, half_size_keep)
