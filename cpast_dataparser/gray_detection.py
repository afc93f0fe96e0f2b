"""Does a photo carry scene color? Gray photos and toned prints (sepia, cyanotype, ...) do not.

A toned print is a gray photo pushed through one toning curve: every pixel's color is a fixed
function of its gray level. In CIELab that means the chroma (a*, b*) of a pixel is predictable
from its lightness L*, and all chroma vectors point into one hue family (that of the toner).
A color photo breaks at least one of the two:

1. Chroma not explained by lightness: objects of different colors at the same lightness (a red
   dome next to gray stone in the same light). Measured as the share of pixels whose chroma is
   far from the toning curve: the median chroma of the pixels of the same lightness (a median,
   so a minority of colored pixels cannot move it).
2. More than one hue: pixels whose hue is far from the image's dominant hue (blue sky over
   orange brick, even when the two never share a lightness).

Statistics are taken on a small copy of the image (area-averaged, which also averages out JPEG
chroma noise and film grain) so that detection costs a few milliseconds per photo.

Limit: a color photo whose scene has a single low-chroma material and hue (a close-up of beige
stone under an overcast sky) is, pixel for pixel, a plausible sepia print, and is called gray;
such photos carry little color anyway, and `color_image_names` of the dataparser overrides it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Tuple

import cv2
import numpy as np

DETECTION_MAX_SIZE = 256
"""Longest side of the copy the statistics are taken on: 65k pixels, enough for a colored object
of 1% of the image to cover ~650 pixels, and small enough to be fast."""

CHROMA_DIFFERENCE = 8.0
"""Lab units. A pixel whose chroma differs this much from what its lightness predicts is colored
differently: 3.5x the just-noticeable difference (2.3), and above the chroma noise of JPEG
compression, film grain and scanners once the image is area-averaged (measured: below 0.1 for
gray scans with channel noise, below 4 for 99% of the pixels of JPEG sepia prints, whose 4:2:0
chroma subsampling smears chroma across sharp edges)."""

HUE_MIN_CHROMA = 4.0
"""Lab units. Pixels with at least this chroma have a hue for the hue test: 1.7x the
just-noticeable difference and 4x the chroma noise of an area-averaged scan, so their hue is
known to about +-15 degrees. (Lower-chroma pixels, e.g. paper white, are left out.)"""

OTHER_HUE_ANGLE_DEGREES = 60.0
"""A pixel with a hue (chroma above HUE_MIN_CHROMA) more than this from the dominant hue is
another color. Toning curves drift in hue between shadows and highlights (sepia
on cream paper, albumen prints: up to ~+-40 degrees); distinct scene colors (sky and brick,
foliage and roof) are 90-180 degrees apart."""

MAX_COLORED_FRACTION = 0.01
"""A photo is color if more than this share of its pixels fails either test: a colored object
covering 1% of the frame counts, while isolated artifacts (colored dust, chromatic aberration
on a few edges) stay below it."""

LIGHTNESS_BIN_WIDTH = 2.5
"""L* units per bin of the toning curve: 40 bins over 0..100, wide enough to hold hundreds of
pixels each (stable medians); the curve is interpolated linearly between bins, so steep curves
(cyanotype shadows, clipped highlights) are followed closely."""


@dataclass
class ColorStatistics:
    """Why a photo was judged gray or color (shares of its pixels)."""

    unexplained_chroma_fraction: float  # chroma far from what the pixel's lightness predicts
    other_hue_fraction: float  # pixels with a hue far from the dominant hue

    @property
    def is_gray(self) -> bool:
        return max(self.unexplained_chroma_fraction, self.other_hue_fraction) <= MAX_COLORED_FRACTION


def is_gray_image(image: np.ndarray, keep: Optional[np.ndarray] = None) -> bool:
    """True for uint8 [H, W] images, and for [H, W, 3] RGB photos without scene color.

    `keep` (bool [H, W], optional): only these pixels count, e.g. a mask that removes a color
    chart, an archive stamp or a passer-by, whose colors the training never sees anyway."""
    if image.ndim == 2 or image.shape[2] == 1:
        return True
    return color_statistics(image, keep).is_gray


def color_statistics(image: np.ndarray, keep: Optional[np.ndarray] = None) -> ColorStatistics:
    """Statistics of an RGB uint8 [H, W, 3] image (any size), over the `keep` pixels if given."""
    lab = _small_lab(image).reshape(-1, 3)  # [num_pixels, 3]: L* in 0..100, a*, b*
    if keep is not None:
        small_keep = _resized_mask(keep, image.shape[:2], lab.shape[0]).reshape(-1)  # [num_pixels]
        if small_keep.any():
            lab = lab[small_keep]
    lightness, chroma = lab[:, 0], lab[:, 1:]  # [num_pixels], [num_pixels, 2]
    predicted = _chroma_predicted_by_lightness(lightness, chroma)  # [num_pixels, 2]
    unexplained = np.linalg.norm(chroma - predicted, axis=1) > CHROMA_DIFFERENCE
    return ColorStatistics(
        unexplained_chroma_fraction=float(unexplained.mean()),
        other_hue_fraction=_other_hue_fraction(chroma),
    )


def _small_size(height: int, width: int) -> Tuple[int, int]:
    """(width, height) of the copy the statistics are taken on."""
    factor = min(1.0, DETECTION_MAX_SIZE / max(height, width))
    return max(1, round(width * factor)), max(1, round(height * factor))


def _small_lab(image: np.ndarray) -> np.ndarray:  # [h, w, 3] float32 Lab
    size = _small_size(*image.shape[:2])
    if size != (image.shape[1], image.shape[0]):
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return cv2.cvtColor(image.astype(np.float32) / 255.0, cv2.COLOR_RGB2LAB)


def _resized_mask(keep: np.ndarray, image_shape, num_pixels: int) -> np.ndarray:  # bool [h, w]
    """The mask at the size of the small copy (it may come at another resolution than the image)."""
    width, height = _small_size(*image_shape)
    resized = cv2.resize(keep.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST) > 0
    assert resized.size == num_pixels
    return resized


def _chroma_predicted_by_lightness(lightness: np.ndarray, chroma: np.ndarray) -> np.ndarray:
    """Per pixel [n, 2], the toning curve at its lightness: the per-bin medians of lightness and
    chroma (robust to a minority of other colors), linearly interpolated between bins so that
    steep curves are followed closely."""
    bins = np.clip((lightness / LIGHTNESS_BIN_WIDTH).astype(np.int64), 0, int(100 / LIGHTNESS_BIN_WIDTH))
    order = np.argsort(bins, kind="stable")
    boundaries = np.flatnonzero(np.diff(bins[order])) + 1
    groups = np.split(order, boundaries)  # pixel indices of each occupied bin, by lightness
    curve_lightness = np.array([np.median(lightness[members]) for members in groups])  # [num_bins]
    curve_chroma = np.array([np.median(chroma[members], axis=0) for members in groups])  # [num_bins, 2]
    return np.stack([np.interp(lightness, curve_lightness, curve_chroma[:, k]) for k in range(2)], axis=1)


def _other_hue_fraction(chroma: np.ndarray) -> float:
    """Share of all pixels that have a hue (chroma > HUE_MIN_CHROMA) far from the dominant hue."""
    magnitude = np.linalg.norm(chroma, axis=1)  # [n]
    colored = magnitude > HUE_MIN_CHROMA
    if not colored.any():
        return 0.0
    colored_chroma = chroma[colored]  # [k, 2]
    dominant = colored_chroma.sum(axis=0)  # chroma-weighted mean hue direction
    if np.linalg.norm(dominant) < 1e-6:  # hues cancel exactly: several colors
        return float(colored.mean())
    dominant /= np.linalg.norm(dominant)
    cosine = colored_chroma @ dominant / magnitude[colored]
    far = cosine < np.cos(np.radians(OTHER_HUE_ANGLE_DEGREES))
    return float(far.sum() / chroma.shape[0])
