"""Small synthetic photos of a building for the gray/color detector: gray, toned and color."""

from __future__ import annotations

import cv2
import numpy as np

HEIGHT, WIDTH = 240, 320


def building_luminance(seed: int = 0) -> np.ndarray:
    """float [H, W] in 0..1: a textured stone facade with shading, dark windows, a sky and a
    dome (whose pixels are `dome_mask`)."""
    rng = np.random.default_rng(seed)
    ys, xs = np.mgrid[0:HEIGHT, 0:WIDTH] / np.array([HEIGHT, WIDTH])[:, None, None]
    stone = 0.55 + 0.25 * xs - 0.1 * ys  # sunlit-to-shade gradient
    texture = cv2.GaussianBlur(rng.normal(0, 0.08, (HEIGHT, WIDTH)), (0, 0), 1.5)
    luminance = stone + texture
    for column in range(40, WIDTH - 40, 50):  # windows
        luminance[120:170, column : column + 18] = 0.12 + 0.05 * rng.random()
    luminance[:60] = 0.75 + 0.2 * ys[:60] * 4  # sky, brighter to the horizon
    dome = dome_mask()
    luminance[dome] = (0.35 + 0.35 * xs + texture)[dome]  # shaded dome, overlapping stone lightness
    return np.clip(luminance, 0.0, 1.0)


def dome_mask() -> np.ndarray:
    """bool [H, W]: an ellipse covering ~5% of the frame."""
    mask = np.zeros((HEIGHT, WIDTH), np.uint8)
    cv2.ellipse(mask, (160, 75), (44, 28), 0, 0, 360, 1, -1)
    return mask.astype(bool)


def to_uint8(image: np.ndarray) -> np.ndarray:
    return (np.clip(image, 0.0, 1.0) * 255 + 0.5).astype(np.uint8)


def gray_photo(seed: int = 0) -> np.ndarray:  # [H, W] uint8
    return to_uint8(building_luminance(seed))


def toned_print(dark_rgb, light_rgb, seed: int = 0) -> np.ndarray:  # [H, W, 3] uint8
    """A gray photo printed with one toner: each gray level maps to one color."""
    gray = building_luminance(seed)[:, :, None]
    return to_uint8((1 - gray) * np.asarray(dark_rgb) + gray * np.asarray(light_rgb))


def sepia_print(seed: int = 0) -> np.ndarray:
    return toned_print((0.16, 0.09, 0.04), (1.0, 0.95, 0.84), seed)


def sepia_filter(seed: int = 0) -> np.ndarray:
    """The classic sepia matrix applied to a gray-as-RGB photo (with its red channel clipping)."""
    gray = np.repeat(building_luminance(seed)[:, :, None], 3, axis=2)
    matrix = np.array([[0.393, 0.769, 0.189], [0.349, 0.686, 0.168], [0.272, 0.534, 0.131]])
    return to_uint8(gray @ matrix.T)


def cyanotype(seed: int = 0) -> np.ndarray:
    return toned_print((0.03, 0.16, 0.42), (0.93, 0.96, 0.99), seed)


def noisy_gray_jpeg(seed: int = 0, quality: int = 60) -> np.ndarray:
    """Gray photo stored as RGB by a color scanner: independent channel noise, then JPEG."""
    rng = np.random.default_rng(seed + 1)
    gray = building_luminance(seed)[:, :, None]
    rgb = to_uint8(gray + rng.normal(0, 4 / 255, (HEIGHT, WIDTH, 3)))
    ok, encoded = cv2.imencode(".jpg", rgb[:, :, ::-1], [cv2.IMWRITE_JPEG_QUALITY, quality])
    return cv2.imdecode(encoded, cv2.IMREAD_COLOR)[:, :, ::-1]


def gray_building_red_dome(seed: int = 0) -> np.ndarray:
    """A color photo of neutral gray stone whose only color is a red dome (~5% of the frame)."""
    gray = building_luminance(seed)
    rgb = np.repeat(gray[:, :, None], 3, axis=2)
    dome = dome_mask()
    rgb[dome] = gray[dome, None] * np.array([1.45, 0.55, 0.45])
    return to_uint8(rgb)


def stone_under_blue_sky(seed: int = 0) -> np.ndarray:
    """Warm gray stone, blue sky: two hues."""
    gray = building_luminance(seed)
    rgb = gray[:, :, None] * np.array([1.04, 1.0, 0.94])
    rgb[:60] = gray[:60, :, None] * np.array([0.62, 0.8, 1.15])
    return to_uint8(rgb)
