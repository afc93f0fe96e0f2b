"""Honest vertex colors where no color photo sees the surface.

A surface's chroma is learned from the color photos alone (gray photos constrain luminance only),
so where none looks the field's chroma is an extrapolation, and it invents hues there. Instead,
each such vertex takes the mean chromaticity that the color photos measured on the seen vertices
most like it, at its own luminance: nearest in position and in a model's material features (the
SDF's geometric feature, which the gray photos' luminance trains, so it tells materials apart
where position alone picks the neighbouring one: columns beside walls, roofs above them). Gray
if no vertex is seen. Measurements: docs/color.md.
"""

from __future__ import annotations

from typing import Optional

import numpy as np
from scipy.spatial import cKDTree

from cpast_studio.utils.colors import LUMINANCE_WEIGHTS

NUM_NEIGHBOURS = 32
"""Seen vertices averaged for each unseen one: one vertex's color is noisy (docs/color.md)."""
MAX_SOURCES = 16_000
"""Seen vertices the hues come from (a fixed random sample): all of them, with 128 neighbours, scored the same in 4x the time."""
FEATURE_DIMENSIONS = 5
"""Principal components of the standardized material features searched in, beside the 3 of the
position: a k-d tree is fast in few dimensions, and 5 or 8 of 15 scored the same."""
QUERY_CHUNK = 16_384
"""Unseen vertices looked up at a time: bounds memory to chunk x NUM_NEIGHBOURS colors."""
MIN_LUMINANCE = 1e-3
"""Below this luminance (colors in [0, 1]) a seen color carries no usable chromaticity."""


def carry_color_to_unseen(colors: np.ndarray, seen: np.ndarray, positions: np.ndarray,
                          features: Optional[np.ndarray] = None) -> np.ndarray:
    """Vertex colors [v, 3] (floats in [0, 1]) where each vertex not `seen` [v] bool by a color
    photo has the mean chromaticity of the NUM_NEIGHBOURS seen vertices nearest in position [v, 3]
    and material `features` [v, f] (search_space), at its own luminance, or darker where that
    would push a channel past 1 (the hue is kept, not clipped); gray where no vertex is seen."""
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
    space = search_space(positions, features)  # [v, d]
    tree = cKDTree(space[sources])
    at_unit_luminance = colors[sources] / luminance[sources, None]  # [s, 3]: chromaticity, luminance 1
    k = min(NUM_NEIGHBOURS, len(sources))
    for start in range(0, len(unseen), QUERY_CHUNK):
        chunk = unseen[start:start + QUERY_CHUNK]
        _, nearest = tree.query(space[chunk], k=k, workers=-1)  # [c, k] (or [c] when k is 1)
        hue = at_unit_luminance[nearest.reshape(len(chunk), -1)].mean(axis=1)  # [c, 3]
        color = hue * luminance[chunk, None]
        carried[chunk] = color / np.maximum(color.max(axis=1, keepdims=True), 1.0)
    return carried


def search_space(positions: np.ndarray, features: Optional[np.ndarray]) -> np.ndarray:
    """[v, 3 + FEATURE_DIMENSIONS]: the positions and the features' principal components, each standardized."""
    if features is None:
        return standardized(positions)
    features = standardized(features)
    if features.shape[1] > FEATURE_DIMENSIONS:
        _, _, axes = np.linalg.svd(features[:: max(1, len(features) // 50_000)], full_matrices=False)  # from a sample
        features = features @ axes[:FEATURE_DIMENSIONS].T
    return standardized(np.c_[positions, features])


def standardized(values: np.ndarray) -> np.ndarray:  # [v, d], each column to mean 0, deviation 1
    return (values - values.mean(axis=0)) / (values.std(axis=0) + 1e-8)
