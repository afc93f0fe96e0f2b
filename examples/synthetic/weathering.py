"""Weathered surfaces for photo sets that SfM can pose: albedo that does not repeat.

The demo's ashlar repeats one block size and one window grid over a whole facade, so feature
matching locks onto the wrong bay. A real facade is irregular at every scale. WeatheredMaterial
wraps a building part's Material and, still as a pure function of the 3-D surface point (every
photo and the ground-truth mesh see the same stone), gives it:
- courses of varying height and blocks of varying length, each block its own tone and grain,
  with mortar joints a few centimetres wide (slabs of varying size on horizontal surfaces);
- stains at several scales: soot patches (metres), rain streaks (long in z), rising damp near
  the ground, lichen spots (decimetres);
- window frames, mullions, sills and panes of differing darkness;
- signs with lettering on the large walls (see signs.py).
"""

from dataclasses import dataclass
from itertools import product

import numpy as np

from .materials import Material, cell_noise, horizontal_coordinate
from .primitives import AxisAlignedSlabs
from .signs import paint_signs

MORTAR_WIDTH = 0.025  # metres of a joint's half width
MORTAR_SHADE = 0.72  # joint albedo relative to the stone beside it
JITTER = 0.3  # a course or block boundary moves by up to this fraction of the mean size


LATTICE_PRIMES = np.array([73856093, 19349663, 83492791], dtype=np.uint64)


def value_noise(points, cell_size):
    """Smooth noise [num] in [0, 1] of points [num, 3]: random values on a grid of cell_size
    (metres; a scalar, or [3] for streaks), smoothly interpolated in between. The lattice hash
    of each axis is computed once for both corners along it ((c + 1) p = c p + p)."""
    scaled = points / np.asarray(cell_size, dtype=float)
    cells = np.floor(scaled)
    weights = scaled - cells
    weights = weights * weights * (3 - 2 * weights)  # smoothstep: no creases at cell faces
    with np.errstate(over="ignore"):
        hashed = cells.astype(np.int64).astype(np.uint64) * LATTICE_PRIMES  # [num, 3]
        corners = [(hashed[:, axis], hashed[:, axis] + LATTICE_PRIMES[axis]) for axis in range(3)]
        total = np.zeros(len(points))
        for i, j, k in product((0, 1), repeat=3):
            weight = (weights[:, 0] if i else 1 - weights[:, 0]) * (weights[:, 1] if j else 1 - weights[:, 1])
            weight *= weights[:, 2] if k else 1 - weights[:, 2]
            total += weight * _scramble(corners[0][i] ^ corners[1][j] ^ corners[2][k])
    return total


def _scramble(h):
    """uint64 [num] -> float [num] in [0, 1): the finalizer of materials.cell_noise."""
    h = (h ^ (h >> np.uint64(13))) * np.uint64(0x5BD1E995)
    h = h ^ (h >> np.uint64(15))
    return (h & np.uint64((1 << 24) - 1)).astype(float) / float(1 << 24)


def irregular_cells(x, size, key):
    """Cells of varying length along x [num] (key [num]: integer per row or wall): index [num], position in the cell [num] and its
    length [num]. Boundary k sits at k * size, moved by up to JITTER * size (random per k and key)."""
    def boundary(k):
        return (k + JITTER * (2 * cell_noise(np.stack([k, key, np.full_like(k, 7.0)], 1)) - 1)) * size

    k = np.floor(x / size)
    index = k - (x < boundary(k)) + (x >= boundary(k + 1))
    start, stop = boundary(index), boundary(index + 1)
    return index, x - start, stop - start


def masonry(along, up, length, height, key):
    """Stone blocks in the plane (along, up) [num] each, key [num] (integer per wall): (tone [num] around 1, distance [num] to the
    nearest joint in metres). Courses of varying height, blocks of varying length, staggered."""
    row, in_row, row_height = irregular_cells(up, height, key)
    column, in_column, column_length = irregular_cells(along + 0.41 * length * row, length, row * 31 + key)
    to_joint = np.minimum.reduce([in_row, row_height - in_row, in_column, column_length - in_column])
    tone = 1 + 0.4 * (cell_noise(np.stack([row, column, key], 1)) - 0.5)
    return tone, to_joint


def mortar(tone, to_joint):
    """Blocks with darker joints and worn (slightly darker) arrises: factor [num]."""
    joint = np.clip((2 * MORTAR_WIDTH - to_joint) / MORTAR_WIDTH, 0, 1)  # 1 in the joint, 0 from 2 widths
    return tone * (1 - (1 - MORTAR_SHADE) * joint) * (1 - 0.08 * np.exp(-to_joint / 0.06))


def face_key(normals):
    """Integer [num] per facing direction (16 azimuths, up, down): different walls, different stones."""
    azimuth = np.round(np.arctan2(normals[:, 1], normals[:, 0]) / (np.pi / 8)).astype(np.int64) % 16
    return np.where(normals[:, 2] > 0.5, 16, np.where(normals[:, 2] < -0.5, 17, azimuth))


def stains(points, normals, offset):
    """Weathering factor [num]: soot patches, rain streaks, rising damp and lichen, plus the grain
    of the stone; offset [3] (metres) moves the noise field, so that each seed weathers differently."""
    moved = points + offset
    soot = 0.5 * value_noise(moved, 7.0) + 0.3 * value_noise(moved, 2.3) + 0.2 * value_noise(moved, 0.8)
    factor = 0.55 + 0.65 * soot
    streaks = value_noise(moved, (0.45, 0.45, 3.5))
    factor *= 1 - 0.6 * np.clip(streaks - 0.5, 0, None)
    low_wall = np.flatnonzero((np.abs(normals[:, 2]) < 0.5) & (points[:, 2] < 4.0))
    damp = np.exp(-np.clip(points[low_wall, 2], 0, None) / 0.9) * value_noise(moved[low_wall], 0.7)
    factor[low_wall] *= 1 - 0.35 * damp
    lichen = np.clip((value_noise(moved + 17.0, 0.3) - 0.68) / 0.1, 0, 1)
    factor *= 1 - 0.3 * lichen
    return factor * (1 + 0.16 * (value_noise(moved, 0.11) - 0.5))


def framed_windows(rgb, points, normals, windows, key):
    """rgb [num, 3] with the openings of `windows` (Material.windows) painted: panes of differing
    darkness behind a cross of mullions, a light frame around them and a stone sill below."""
    u = horizontal_coordinate(points, normals) / windows["bay"]
    z = (points[:, 2] - windows["z0"]) / windows["floor"]
    bay, floor = np.floor(u), np.floor(z)
    across = (u - bay - 0.5) * windows["bay"]  # [num] metres from the opening's centre line
    above = (z - floor - 0.5) * windows["floor"]
    half_width, half_height = windows.get("width", 0.22) * windows["bay"], windows.get("height", 0.28) * windows["floor"]
    on_wall = (floor >= 0) & (floor < windows["floors"]) & (np.abs(normals[:, 2]) < 0.3)
    frame = 0.09
    opening = on_wall & (np.abs(across) < half_width) & (np.abs(above) < half_height)
    surround = on_wall & (np.abs(across) < half_width + frame) & (np.abs(above) < half_height + frame) & ~opening
    sill = on_wall & (np.abs(across) < half_width + 0.2) & (above < -half_height - frame) & (above > -half_height - frame - 0.16)
    window_id = np.stack([bay, floor, face_key(normals) + 32 * key], 1)
    paint = 0.55 + 0.3 * cell_noise(window_id)  # [num] each window's frame paint
    mullion = (np.abs(across) < 0.035) | (np.abs(above - 0.3 * half_height) < 0.035)
    pane_id = np.stack([bay * 4 + (across > 0) * 2 + (above > 0.3 * half_height), floor, window_id[:, 2]], 1)
    glass = 0.05 + 0.16 * cell_noise(pane_id) + 0.04 * above / half_height
    rgb[sill] *= 1.12
    rgb[surround | (opening & mullion)] = paint[surround | (opening & mullion), None]
    rgb[opening & ~mullion] = glass[opening & ~mullion, None]
    return rgb


@dataclass
class WeatheredMaterial:
    """A part's Material, weathered; same colours on average, same windows, signs where asked."""

    base: Material
    offset: np.ndarray  # [3] metres: this scene's place in the noise field
    key: int  # this scene's random key for blocks, windows and signs
    signs: bool = False

    def albedo(self, points, normals):
        """Albedo [num, 3] at surface points [num, 3] with normals [num, 3]."""
        factor = self._stone(points, normals) * stains(points, normals, self.offset)
        rgb = np.clip(np.asarray(self.base.base)[None, :] * factor[:, None], 0, 1)
        if self.base.windows is not None:
            rgb = framed_windows(rgb, points, normals, self.base.windows, self.key)
        if self.signs:
            rgb = paint_signs(rgb, points, normals, face_key(normals) + 32 * self.key)
        return rgb

    def _stone(self, points, normals):
        """Irregular masonry for ashlar walls and paving, the base pattern for everything else."""
        params = self.base.params
        if self.base.pattern not in ("ashlar", "paving"):
            return self.base.pattern_factor(points, normals)
        faces = face_key(normals) + 32 * self.key
        slab = params.get("slab", 1.2)
        tone, to_joint = masonry(points[:, 0], points[:, 1], slab * 1.3, slab, faces)
        if self.base.pattern == "ashlar":
            wall_tone, wall_joint = masonry(horizontal_coordinate(points, normals), points[:, 2],
                                            params.get("block", 1.3), params.get("course", 0.6), faces)
            vertical = np.abs(normals[:, 2]) < 0.5
            tone, to_joint = np.where(vertical, wall_tone, tone), np.where(vertical, wall_joint, to_joint)
        return mortar(1 + (tone - 1) * params.get("contrast", 0.16) / 0.16, to_joint)


def is_large_wall(solid):
    """Boxes at least 5 m high and 6 m wide: where signs hang."""
    lo, hi = solid.hull_points.min(axis=0), solid.hull_points.max(axis=0)
    is_box = len(solid.constraints) == 1 and isinstance(solid.constraints[0], AxisAlignedSlabs)
    return is_box and hi[2] - lo[2] >= 5 and max(hi[:2] - lo[:2]) >= 6


def weather_building(building, rng):
    """Give every solid of the building (the plaza included) a WeatheredMaterial, in place."""
    offset, key = rng.uniform(-500, 500, 3), int(rng.integers(1 << 16))
    for solid in building.solids:
        solid.material = WeatheredMaterial(solid.material, offset, key, signs=is_large_wall(solid))
    return building
