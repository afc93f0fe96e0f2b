"""Film scans: how the photos of the SfM photo set (800-1600 px, --textured) are developed.

A ScanStyle is a PhotoStyle plus what a scanned print shows at that size: film grain in clumps
of a pixel or two, blur that grows with the scan's resolution, exposure that errs more and
drifts across the print, dust specks and hairline scratches.
"""

from dataclasses import dataclass

import cv2
import numpy as np

from .render import PhotoStyle, develop, sample_style

DEMO_LONG_SIDE = 320  # px: the demo's largest photos, whose blur sample_style draws


@dataclass
class ScanStyle(PhotoStyle):
    grain_size: float = 0.0  # px: standard deviation of the grain clumps
    gradient: tuple = (0.0, 0.0)  # relative exposure change from the print's left to right, top to bottom
    dust: int = 0  # specks
    scratches: int = 0

    def falloff(self, height, width):
        """Vignetting times a linear drift across the print (uneven development or scanning)."""
        y, x = np.mgrid[0:height, 0:width]
        drift = 1 + self.gradient[0] * ((x + 0.5) / width - 0.5) + self.gradient[1] * ((y + 0.5) / height - 0.5)
        return super().falloff(height, width) * drift

    def grain_noise(self, rng, shape):
        """Grain clumped by a Gaussian of grain_size px, with the style's standard deviation."""
        noise = rng.normal(0, 1, shape).astype(np.float32)
        clumped = cv2.GaussianBlur(noise, (0, 0), self.grain_size).reshape(shape)
        return clumped * (self.grain / max(float(clumped.std()), 1e-6))


def sample_scan_style(rng, mode, long_side):
    """Developing parameters of a scan whose longest side is long_side px; monochrome ones are
    older, as in sample_style: grainier, blurrier, dustier."""
    fields = sample_style(rng, mode).__dict__
    old = mode != "color"
    resolution = (long_side / DEMO_LONG_SIDE) ** 0.3  # blur in px grows with the scan's size, more slowly
    fields.update(exposure=float(np.exp(rng.uniform(np.log(0.45), np.log(1.35)))),
                  blur_sigma=fields["blur_sigma"] * resolution,
                  grain=rng.uniform(0.015, 0.045) if old else rng.uniform(0.005, 0.012))
    return ScanStyle(**fields, grain_size=float(rng.uniform(0.5, 1.1)),
                     gradient=tuple(rng.uniform(-0.25, 0.25, 2).round(4)),
                     dust=int(rng.integers(10, 120)) if old else 0, scratches=int(rng.integers(0, 4)) if old else 0)


def develop_scan(radiance, style, rng):
    """uint8 photo ([H, W] or [H, W, 3]): develop(), then the dust and scratches of the print."""
    photo = develop(radiance, style, rng)
    height, width = photo.shape[:2]
    for _ in range(style.dust):
        center = (int(rng.integers(width)), int(rng.integers(height)))
        shade = int(rng.choice([rng.integers(0, 50), rng.integers(200, 256)]))
        cv2.circle(photo, center, int(rng.integers(1, 4)), _ink(photo, shade), -1, cv2.LINE_AA)
    for _ in range(style.scratches):
        start = rng.uniform([0, 0], [width, height])
        end = start + rng.normal(0, 0.12 * max(width, height), 2)
        cv2.line(photo, tuple(int(v) for v in start), tuple(int(v) for v in end), _ink(photo, 225), 1, cv2.LINE_AA)
    return photo


def _ink(photo, shade):
    return shade if photo.ndim == 2 else (shade, shade, shade)
