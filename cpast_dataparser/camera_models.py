"""COLMAP camera models -> pinhole intrinsics plus OpenCV distortion (k1, k2, p1, p2)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from cpast_studio.utils.errors import CpastUserError


@dataclass(frozen=True)
class Intrinsics:
    """One COLMAP camera: size in pixels, pinhole parameters (pixel centers at +0.5) and
    OpenCV distortion."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    distortion: tuple  # (k1, k2, p1, p2)


def _simple_pinhole(p: Sequence[float]):  # f, cx, cy
    return p[0], p[0], p[1], p[2], (0.0, 0.0, 0.0, 0.0)


def _pinhole(p: Sequence[float]):  # fx, fy, cx, cy
    return p[0], p[1], p[2], p[3], (0.0, 0.0, 0.0, 0.0)


def _simple_radial(p: Sequence[float]):  # f, cx, cy, k
    return p[0], p[0], p[1], p[2], (p[3], 0.0, 0.0, 0.0)


def _radial(p: Sequence[float]):  # f, cx, cy, k1, k2
    return p[0], p[0], p[1], p[2], (p[3], p[4], 0.0, 0.0)


def _opencv(p: Sequence[float]):  # fx, fy, cx, cy, k1, k2, p1, p2
    return p[0], p[1], p[2], p[3], (p[4], p[5], p[6], p[7])


PARAMETER_READERS = {
    "SIMPLE_PINHOLE": (3, _simple_pinhole),
    "PINHOLE": (4, _pinhole),
    "SIMPLE_RADIAL": (4, _simple_radial),
    "RADIAL": (5, _radial),
    "OPENCV": (8, _opencv),
}
SUPPORTED_MODELS = ", ".join(PARAMETER_READERS)


def intrinsics_from_colmap(model_name: str, width: int, height: int, params: Sequence[float], source: Path) -> Intrinsics:
    """Intrinsics of a COLMAP camera; `source` (the model folder) names the file in errors."""
    if model_name not in PARAMETER_READERS:
        raise CpastUserError(
            f"{source}: camera model {model_name} is not supported (supported: {SUPPORTED_MODELS}); "
            "re-run COLMAP with one of them, or undistort the images with `colmap image_undistorter`."
        )
    num_params, reader = PARAMETER_READERS[model_name]
    params = [float(value) for value in params]
    if len(params) != num_params:
        raise CpastUserError(f"{source}: a {model_name} camera needs {num_params} parameters, got {len(params)}.")
    if not np.all(np.isfinite(params)) or width <= 0 or height <= 0:
        raise CpastUserError(f"{source}: a {model_name} camera has invalid size or parameters {params}.")
    fx, fy, cx, cy, distortion = reader(params)
    if fx <= 0 or fy <= 0:
        raise CpastUserError(f"{source}: a {model_name} camera has a non-positive focal length {fx}, {fy}.")
    return Intrinsics(int(width), int(height), fx, fy, cx, cy, tuple(float(d) for d in distortion))
