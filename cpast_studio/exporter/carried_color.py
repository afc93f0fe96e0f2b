"""Honest vertex colors where no color photo sees the surface.

A surface's chroma is learned from the color photos alone (gray photos constrain luminance only),
so where none looks the field's chroma is an extrapolation, and it invents hues there. Instead,
each such vertex takes the mean chromaticity that the color photos measured on the seen vertices
most like it, at its own luminance: nearest in position and in slope (how far the surface faces
up: walls, roofs and the ground of a building are mostly of different materials, and a roof
beside a wall is nearer the wall in position alone). The mean is over a wide neighbourhood, as
the field's measured hue has blotches that a few neighbours share. The mean changes slowly, so it
is computed at one unseen vertex per small cell of the search space, and each unseen vertex takes
its nearest such vertex's. Gray if no vertex is seen. Measurements: docs/color.md.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
import scipy.sparse
import trimesh
from scipy.spatial import cKDTree

from cpast_studio.utils.colors import LUMINANCE_WEIGHTS
from cpast_studio.utils.progress import progress_bar

NUM_NEIGHBOURS = 1024
"""Seen vertices averaged for each unseen one: 32 carried the blotches of the seen patch next to it; 512-1,024 scored alike (docs/color.md)."""
MAX_SOURCES = 64_000
"""Seen vertices the hues come from (a fixed random sample beyond that): all of them at resolution 256."""
SLOPE_WEIGHT = 0.5
"""The standardized slope's weight beside the 3 standardized coordinates: 0.75 scored alike, 1 worse on the demo (docs/color.md)."""
NORMAL_SMOOTHING_STEPS = 20
"""Times each vertex normal is averaged with its neighbours' before the slope is read: marching cubes' normals
tilt by ~10 degrees from vertex to vertex, which reads walls as sloped."""
REPRESENTATIVE_CELL = 0.1
"""Side of the cells (standardized units) with one hue computed each: a tenth of the 1,024 neighbours' typical
reach; scores within 0.001 of computing every vertex's, 4-20 times faster (docs/color.md)."""
QUERY_CHUNK = 2048
"""Vertices looked up at a time: bounds memory to chunk x NUM_NEIGHBOURS colors (50 MB)."""
MIN_LUMINANCE = 1e-3
"""Below this luminance (colors in [0, 1]) a seen color carries no usable chromaticity."""
MIN_UP_AGREEMENT = 0.5
"""Length of the mean of the cameras' unit up vectors below which they define no up: photos of a building
are taken nearly upright (0.98 on the generated scenes); photos from every side of a small object are not."""


def carry_color_to_unseen(colors: np.ndarray, seen: np.ndarray, positions: np.ndarray,
                          slopes: Optional[np.ndarray] = None,
                          representative_cell: Optional[float] = REPRESENTATIVE_CELL) -> np.ndarray:
    """Vertex colors [v, 3] (floats in [0, 1]) where each vertex not `seen` [v] bool by a color
    photo has the mean chromaticity of the NUM_NEIGHBOURS seen vertices nearest in position [v, 3]
    and `slopes` [v] (surface_slopes; None: position alone), at its own luminance, or darker where
    that would push a channel past 1 (the hue is kept, not clipped); gray where no vertex is seen.
    The mean is that of the nearest representative (one_per_cell; None: every unseen vertex's own)."""
    weights = np.asarray(LUMINANCE_WEIGHTS)
    luminance = colors @ weights  # [v]
    sources = np.flatnonzero(seen & (luminance > MIN_LUMINANCE))
    unseen = np.flatnonzero(~seen)
    carried = colors.copy()
    if len(unseen) == 0:
        return carried
    if len(sources) == 0:
        carried[unseen] = luminance[unseen, None]
        return carried
    if len(sources) > MAX_SOURCES:
        sources = np.sort(np.random.default_rng(0).choice(sources, MAX_SOURCES, replace=False))
    space = search_space(positions, slopes)  # [v, d]
    at_unit_luminance = colors[sources] / luminance[sources, None]  # [s, 3]: chromaticity, luminance 1
    if representative_cell is None:
        hue = mean_hue_of_nearest(space[unseen], space[sources], at_unit_luminance)  # [u, 3]
    else:
        representatives = unseen[one_per_cell(space[unseen], representative_cell)]  # [r]
        representative_hue = mean_hue_of_nearest(space[representatives], space[sources], at_unit_luminance)  # [r, 3]
        _, nearest = cKDTree(space[representatives]).query(space[unseen], workers=-1)  # [u]
        hue = representative_hue[nearest]
    color = hue * luminance[unseen, None]
    carried[unseen] = color / np.maximum(color.max(axis=1, keepdims=True), 1.0)
    return carried


def mean_hue_of_nearest(queries: np.ndarray, sources: np.ndarray, source_hues: np.ndarray) -> np.ndarray:
    """[q, 3]: the mean of `source_hues` [s, 3] over the NUM_NEIGHBOURS `sources` [s, d] nearest each of `queries` [q, d]."""
    tree = cKDTree(sources)
    k = min(NUM_NEIGHBOURS, len(sources))
    hues = np.empty((len(queries), 3))
    starts = range(0, len(queries), QUERY_CHUNK)
    for start in progress_bar(starts, "carrying color to unseen vertices", unit="chunk", disable=len(starts) < 4):
        chunk = queries[start:start + QUERY_CHUNK]
        _, nearest = tree.query(chunk, k=k, workers=-1)  # [c, k] (or [c] when k is 1)
        hues[start:start + QUERY_CHUNK] = source_hues[nearest.reshape(len(chunk), -1)].mean(axis=1)
    return hues


def one_per_cell(points: np.ndarray, cell: float) -> np.ndarray:
    """Indices of the first of `points` [n, d] in each occupied cube of side `cell`."""
    _, first = np.unique(np.floor(points / cell).astype(np.int64), axis=0, return_index=True)
    return first


def search_space(positions: np.ndarray, slopes: Optional[np.ndarray]) -> np.ndarray:
    """[v, 3] or [v, 4]: the standardized positions, and the standardized slopes times SLOPE_WEIGHT."""
    if slopes is None:
        return standardized(positions)
    return np.c_[standardized(positions), SLOPE_WEIGHT * standardized(slopes[:, None])]


def surface_slopes(mesh: trimesh.Trimesh, up: np.ndarray) -> np.ndarray:
    """[v] |normal . up| in [0, 1] (0 on walls, 1 on the ground) of the mesh's vertex normals,
    each averaged NORMAL_SMOOTHING_STEPS times with its edge neighbours'; `up` [3] a unit vector."""
    averaging = neighbour_averaging(np.asarray(mesh.faces), len(mesh.vertices))
    normals = np.asarray(mesh.vertex_normals, dtype=np.float64)  # [v, 3]
    for _ in range(NORMAL_SMOOTHING_STEPS):
        normals = averaging @ normals
    return np.abs(normals @ up) / np.maximum(np.linalg.norm(normals, axis=1), 1e-12)


def neighbour_averaging(faces: np.ndarray, count: int) -> scipy.sparse.csr_matrix:
    """[v, v] rows summing to 1: each vertex and its edge neighbours alike, from `faces` [f, 3]. Each face
    adds its edges both ways, so an edge of a closed mesh counts twice, and so does the vertex itself."""
    faces = faces.astype(np.int32 if count < 2**31 else np.int64)
    turned = np.roll(faces, -1, axis=1).ravel()  # [3 f]: each corner's next corner
    vertices = np.arange(count, dtype=faces.dtype)
    rows, columns = np.concatenate([faces.ravel(), turned, vertices]), np.concatenate([turned, faces.ravel(), vertices])
    weights = np.concatenate([np.ones(2 * faces.size, np.float32), np.full(count, 2.0, np.float32)])
    averaging = scipy.sparse.csr_matrix((weights, (rows, columns)), shape=(count, count))  # repeated entries summed
    averaging.data /= np.repeat(np.asarray(averaging.sum(axis=1), dtype=np.float32).ravel(), np.diff(averaging.indptr))
    return averaging


def cameras_up(camera_to_worlds: np.ndarray) -> Optional[np.ndarray]:
    """[3] unit: the cameras' average up direction (-y of OpenCV axes, as image rows grow downwards)
    from [n, 3, 4] poses; None when they disagree too much to define one (photos from every side
    of an object held in the hand)."""
    up = -np.asarray(camera_to_worlds)[:, :, 1].mean(axis=0)
    norm = np.linalg.norm(up)
    return up / norm if norm > MIN_UP_AGREEMENT else None


def standardized(values: np.ndarray) -> np.ndarray:  # [v, d], each column to mean 0, deviation 1
    return (values - values.mean(axis=0)) / (values.std(axis=0) + 1e-8)
