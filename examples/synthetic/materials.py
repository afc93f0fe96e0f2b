"""Procedural albedo: colour as a pure function of the 3-D surface point.

Because the texture depends only on the local-frame position (and the surface
normal, to pick the in-plane coordinate), every photo sees the same stone
courses, windows and paving joints, which gives the images the texture that
photogrammetry needs, and the ground-truth mesh gets the same colours.
"""

from dataclasses import dataclass, field

import numpy as np


def encode_srgb(linear):
    """Linear RGB in [0, 1] -> sRGB-encoded RGB in [0, 1] (IEC 61966-2-1), as 8-bit colours are read."""
    linear = np.clip(linear, 0, 1)
    return np.where(linear <= 0.0031308, 12.92 * linear, 1.055 * linear ** (1 / 2.4) - 0.055)


def cell_noise(cells):
    """Deterministic pseudo-random value in [0, 1) per integer cell; cells [num, k] -> [num]."""
    cells = np.asarray(cells, dtype=np.int64).astype(np.uint64)
    primes = np.array([73856093, 19349663, 83492791], dtype=np.uint64)[: cells.shape[1]]
    with np.errstate(over="ignore"):
        h = np.bitwise_xor.reduce(cells * primes, axis=1)
        h = (h ^ (h >> np.uint64(13))) * np.uint64(0x5BD1E995)
        h = h ^ (h >> np.uint64(15))
    return (h % np.uint64(1 << 24)).astype(float) / float(1 << 24)


def horizontal_coordinate(points, normals):
    """Arc-length-like coordinate along a vertical surface: position along its horizontal tangent."""
    tangent = np.stack([-normals[:, 1], normals[:, 0]], axis=1)  # [num, 2]
    length = np.linalg.norm(tangent, axis=1, keepdims=True)
    tangent = np.where(length > 1e-6, tangent / np.maximum(length, 1e-6), [1.0, 0.0])
    return np.sum(points[:, :2] * tangent, axis=1)


def _ashlar(points, normals, course_height, block_length, contrast):
    """Factor [num] of dressed-stone walls: staggered blocks and darker mortar joints."""
    u = horizontal_coordinate(points, normals)
    row = np.floor(points[:, 2] / course_height)
    shifted_u = u / block_length + 0.5 * (row % 2)
    block = np.floor(shifted_u)
    joint = (points[:, 2] / course_height - row < 0.07) | (shifted_u - block < 0.04)
    vertical = np.abs(normals[:, 2]) < 0.5
    variation = 1 + contrast * (cell_noise(np.stack([row, block], 1)) - 0.5)
    return np.where(vertical, variation * np.where(joint, 0.78, 1.0), _paving(points, 1.2, contrast))


def _paving(points, slab_size, contrast):
    """Factor [num] of square slabs with joints, on horizontal surfaces."""
    cells = np.floor(points[:, :2] / slab_size)
    frac = points[:, :2] / slab_size - cells
    joint = (frac < 0.05).any(axis=1)
    variation = 1 + contrast * (cell_noise(cells) - 0.5)
    return variation * np.where(joint, 0.72, 1.0)


def _windows(points, normals, params):
    """Mask [num] of window openings on vertical walls: a grid of floors x bays."""
    u = horizontal_coordinate(points, normals) / params["bay"]
    z = (points[:, 2] - params["z0"]) / params["floor"]
    in_bay = np.abs(u - np.floor(u) - 0.5) < params.get("width", 0.22)
    in_floor = (z >= 0) & (z < params["floors"]) & (np.abs(z - np.floor(z) - 0.5) < params.get("height", 0.28))
    return in_bay & in_floor & (np.abs(normals[:, 2]) < 0.3)


def _ribs(points, params):
    """Factor [num] of dome ribs and tile rows around a vertical axis."""
    rel = points - np.asarray(params["center"])
    azimuth = np.arctan2(rel[:, 1], rel[:, 0]) / (2 * np.pi) * params["num_ribs"]
    rib = np.abs(azimuth - np.round(azimuth)) < 0.06
    elevation_row = np.floor(np.arctan2(rel[:, 2], np.linalg.norm(rel[:, :2], axis=1)) / 0.09)
    tiles = 1 + 0.12 * (cell_noise(np.stack([elevation_row, np.floor(azimuth * 4)], 1)) - 0.5)
    return tiles * np.where(rib, 0.7, 1.0)


@dataclass
class Material:
    """Base colour (linear RGB in [0, 1]) times a procedural pattern.

    pattern: "plain", "ashlar", "paving", "ribs" or "slate"; `windows` (dict of
    bay, floor, z0, floors) cuts dark openings into vertical walls.
    """

    base: tuple
    pattern: str = "plain"
    params: dict = field(default_factory=dict)
    windows: dict = None
    window_color: tuple = (0.10, 0.10, 0.11)

    def albedo(self, points, normals):
        """Albedo [num, 3] at surface points [num, 3] with normals [num, 3]."""
        factor = self.pattern_factor(points, normals)
        rgb = np.clip(np.asarray(self.base)[None, :] * factor[:, None], 0, 1)
        if self.windows is not None:
            rgb[_windows(points, normals, self.windows)] = self.window_color
        return rgb

    def pattern_factor(self, points, normals):
        """Multiplicative pattern [num] on the base colour at points [num, 3] with normals [num, 3]."""
        contrast = self.params.get("contrast", 0.16)
        if self.pattern == "ashlar":
            return _ashlar(points, normals, self.params.get("course", 0.6), self.params.get("block", 1.3), contrast)
        if self.pattern == "paving":
            return _paving(points, self.params.get("slab", 1.5), contrast)
        if self.pattern == "ribs":
            return _ribs(points, self.params)
        if self.pattern == "slate":
            rows = np.floor(points[:, 2] / 0.35)
            shingle = np.floor(horizontal_coordinate(points, normals) / 0.5 + 0.5 * (rows % 2))
            return 1 + contrast * (cell_noise(np.stack([rows, shingle], 1)) - 0.5)
        return 1 + 0.5 * contrast * (cell_noise(np.floor(points / 0.4)) - 0.5)
