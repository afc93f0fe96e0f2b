"""COLMAP's dense array files (depth maps, normal maps): `stereo/depth_maps/<image name>.<kind>.bin`.

The format (COLMAP's mvs::Mat::Write): an ASCII header `width&height&channels&`, then
width * height * channels little-endian float32 values, channel by channel, each channel row
by row. Depth maps have one channel (the z coordinate in the camera frame; 0 = no depth),
normal maps three (a unit normal in the camera frame, pointing towards the camera).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from cpast_studio.utils.errors import CpastUserError

MAX_HEADER_BYTES = 64
"""Three integers and three '&' fit in far fewer."""


def write_array(path: Path, array: np.ndarray) -> None:
    """Write a [H, W] or [H, W, C] array in COLMAP's format."""
    array = np.asarray(array, dtype="<f4")
    planes = array[None] if array.ndim == 2 else np.moveaxis(array, 2, 0)  # [C, H, W]
    channels, height, width = planes.shape
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "wb") as file:
        file.write(f"{width}&{height}&{channels}&".encode("ascii"))
        file.write(np.ascontiguousarray(planes).tobytes())


def read_array(path: Path) -> np.ndarray:
    """A [H, W] (one channel) or [H, W, C] float32 array from a COLMAP .bin array file."""
    if not path.is_file():
        raise CpastUserError(f"{path}: file not found.")
    data = path.read_bytes()
    fields = data[:MAX_HEADER_BYTES].split(b"&", 3)
    try:
        width, height, channels = (int(field) for field in fields[:3])
    except ValueError:
        raise CpastUserError(f"{path}: not a COLMAP array file (no 'width&height&channels&' header).") from None
    offset = sum(len(field) + 1 for field in fields[:3])
    if len(data) - offset != width * height * channels * 4 or min(width, height, channels) <= 0:
        raise CpastUserError(f"{path}: truncated or malformed COLMAP array ({width}x{height}x{channels} float32 expected).")
    planes = np.frombuffer(data, dtype="<f4", offset=offset).reshape(channels, height, width)
    return planes[0].copy() if channels == 1 else np.ascontiguousarray(np.moveaxis(planes, 0, 2))
