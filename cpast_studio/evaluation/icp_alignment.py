"""A similarity (scale, rotation, translation) that brings a roughly aligned surface onto the
ground truth: point-to-point ICP with scale, in stages of shrinking correspondence distance.

A mesh reconstructed from poses that SfM found is in SfM's frame; aligning its cameras to the
true ones leaves the frame off where the cameras are (a scan's focal length trades against its
distance, so camera centres are off along their axes while the surface they see is not).
Tanks and Temples' evaluation refines its trajectory alignment the same way, by ICP with scale on
the cropped clouds, before it scores (docs/sfm.md, section "2026-12-24 (later)").
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Sequence

import numpy as np

STAGES = (0.05, 0.02, 0.01)
"""Correspondence distances, fractions of the width: a pair farther apart is no correspondence.
Wide first to pull a frame a few % off, then at the medium threshold, where the scores look."""
MAX_ITERATIONS = 30
"""Per stage; ICP stops earlier once a step moves the points by less than STEP_TOLERANCE."""
STEP_TOLERANCE = 1e-6
"""Of the width: a step that moves no point farther than this ends the stage."""


@dataclass
class Similarity:
    scale: float
    rotation: np.ndarray  # [3, 3]
    translation: np.ndarray  # [3]

    @classmethod
    def identity(cls) -> "Similarity":
        return cls(1.0, np.eye(3), np.zeros(3))

    def apply(self, points: np.ndarray) -> np.ndarray:
        """points [n, 3] moved: scale * R p + t."""
        return self.scale * points @ self.rotation.T + self.translation

    def after(self, first: "Similarity") -> "Similarity":
        """This similarity applied after `first`."""
        return Similarity(self.scale * first.scale, self.rotation @ first.rotation,
                          self.scale * self.rotation @ first.translation + self.translation)

    def matrix(self) -> np.ndarray:
        """[4, 4] homogeneous form."""
        matrix = np.eye(4)
        matrix[:3, :3], matrix[:3, 3] = self.scale * self.rotation, self.translation
        return matrix

    def rotation_degrees(self) -> float:
        return float(np.degrees(np.arccos(np.clip((np.trace(self.rotation) - 1) / 2, -1.0, 1.0))))


def fit_similarity(source: np.ndarray, target: np.ndarray) -> Similarity:
    """The least-squares similarity taking source [n, 3] onto target [n, 3] (Umeyama 1991)."""
    source_mean, target_mean = source.mean(axis=0), target.mean(axis=0)
    source_centered, target_centered = source - source_mean, target - target_mean
    covariance = target_centered.T @ source_centered / len(source)  # [3, 3]
    u, singular, vt = np.linalg.svd(covariance)
    sign = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])  # a rotation, never a reflection
    rotation = u @ sign @ vt
    scale = float(np.trace(np.diag(singular) @ sign) / max((source_centered ** 2).sum() / len(source), 1e-300))
    return Similarity(scale, rotation, target_mean - scale * rotation @ source_mean)


def refine_alignment(source: np.ndarray, closest_on_target: Callable[[np.ndarray, float], tuple],
                     width: float, stages: Sequence[float] = STAGES) -> tuple[Similarity, dict]:
    """(Similarity, stats) that brings the source points [n, 3] onto the target surface.

    closest_on_target(points [n, 3], cap) -> (distances [n], inf beyond cap; faces [n]; closest points
    [n, 3]), as mesh_metrics.SurfaceIndex.closest_points.
    Stats, in units of the width: how far it moves the source points (median), the share of them
    within the last stage's distance after it, and their RMS distance."""
    alignment = Similarity.identity()
    for stage in stages:
        max_distance = stage * width
        for _ in range(MAX_ITERATIONS):
            moved = alignment.apply(source)
            distances, _, closest = closest_on_target(moved, max_distance)
            paired = np.isfinite(distances)
            if paired.sum() < 3:
                raise ValueError(f"fewer than 3 of its points lie within {stage:.0%} of the width of it")
            step = fit_similarity(moved[paired], closest[paired])
            alignment = step.after(alignment)
            if np.abs(step.apply(moved) - moved).max() < STEP_TOLERANCE * width:
                break
    moved = alignment.apply(source)
    distances, _, _ = closest_on_target(moved, stages[-1] * width)
    paired = np.isfinite(distances)
    stats = {"median_shift": float(np.median(np.linalg.norm(moved - source, axis=1)) / width),
             "paired_share": float(paired.mean()),
             "rms_distance": float(np.sqrt(np.mean(distances[paired] ** 2)) / width) if paired.any() else None}
    return alignment, stats
