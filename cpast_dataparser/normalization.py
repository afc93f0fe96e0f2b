"""The map from COLMAP's world frame to the normalized frame, where the scene fits the unit sphere.

    normalized = scale * (rotation @ (world - center))
               = scale * (transform @ [world; 1]),   transform = [rotation | -rotation @ center]

`rotation` turns the cameras' average up direction into +z (so exported meshes stand upright
in viewers); `center` and `scale = 1 / radius` come from the sparse points, robustly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence

import numpy as np

from cpast_studio.utils.errors import CpastUserError

MIN_TRACK_LENGTH_FOR_CENTER = 3
"""Points seen by at least 3 images are well triangulated; two-view points hold most of the
mismatches and far background. (All points are used if fewer than MIN_POINTS_FOR_CENTER
qualify.)"""

MIN_POINTS_FOR_CENTER = 10

FAR_OUT_FENCE = 3.0
"""Points farther from the center than Q3 + 3 IQR of the distances (Tukey's far-out fence) are
outliers (background, mismatches) whatever their share; a spire or a tower stays inside it."""


@dataclass
class Normalization:
    rotation: np.ndarray  # [3, 3]
    center: np.ndarray  # [3], COLMAP world frame
    radius: float  # COLMAP world units; becomes 1

    @property
    def scale(self) -> float:
        return 1.0 / self.radius

    @property
    def transform(self) -> np.ndarray:  # [3, 4]
        return np.concatenate([self.rotation, -(self.rotation @ self.center)[:, None]], axis=1)

    def points_to_normalized(self, points: np.ndarray) -> np.ndarray:  # [n, 3] -> [n, 3]
        return self.scale * ((points - self.center) @ self.rotation.T)

    def poses_to_normalized(self, camera_to_worlds: np.ndarray) -> np.ndarray:  # [n, 3, 4] -> [n, 3, 4]
        rotations = np.einsum("ij,njk->nik", self.rotation, camera_to_worlds[:, :, :3])
        origins = self.points_to_normalized(camera_to_worlds[:, :, 3])
        return np.concatenate([rotations, origins[:, :, None]], axis=2)


def camera_to_worlds_from_cam_from_worlds(cam_from_worlds: np.ndarray) -> np.ndarray:  # [n, 3, 4] -> [n, 3, 4]
    """Invert COLMAP's world-to-camera poses (OpenCV axes are kept: x right, y down, z forward)."""
    rotations = cam_from_worlds[:, :, :3].transpose(0, 2, 1)  # [n, 3, 3]
    origins = -np.einsum("nij,nj->ni", rotations, cam_from_worlds[:, :, 3])  # [n, 3]
    return np.concatenate([rotations, origins[:, :, None]], axis=2)


def compute_normalization(
    points: np.ndarray,  # [num_points, 3], world frame
    track_lengths: np.ndarray,  # [num_points]
    camera_to_worlds: np.ndarray,  # [num_images, 3, 4], world frame
    radius_percentile: float,
    radius_margin: float,
    orient_up: bool,
    center_override: Optional[Sequence[float]] = None,
    radius_override: Optional[float] = None,
    source: str = "",
) -> Normalization:
    """Center: per-axis median of the well-triangulated points (a median ignores any share of
    outliers below 50%). Radius: `radius_percentile` of their distances to the center, those
    beyond the far-out fence left out, times `radius_margin`. Overrides are in COLMAP world
    units and used as given."""
    if len(points) == 0:
        raise CpastUserError(f"{source}: the COLMAP model has no 3D points; cannot place the scene.")
    reliable = points[track_lengths >= MIN_TRACK_LENGTH_FOR_CENTER]
    if len(reliable) < MIN_POINTS_FOR_CENTER:
        reliable = points
    center = np.median(reliable, axis=0) if center_override is None else np.asarray(center_override, dtype=np.float64)
    if radius_override is not None:
        radius = float(radius_override)
    else:
        distances = np.linalg.norm(reliable - center, axis=1)
        radius = float(np.quantile(within_far_out_fence(distances), radius_percentile)) * radius_margin
    if not np.isfinite(radius) or radius <= 0.0 or not np.all(np.isfinite(center)):
        raise CpastUserError(f"{source}: the 3D points give a degenerate scene size (radius {radius}); set scene_radius.")
    rotation = up_to_z_rotation(camera_to_worlds) if orient_up else np.eye(3)
    return Normalization(rotation, center, radius)


def within_far_out_fence(distances: np.ndarray) -> np.ndarray:  # [n] -> [k]
    first_quartile, third_quartile = np.quantile(distances, [0.25, 0.75])
    return distances[distances <= third_quartile + FAR_OUT_FENCE * (third_quartile - first_quartile)]


def up_to_z_rotation(camera_to_worlds: np.ndarray) -> np.ndarray:  # [n, 3, 4] -> [3, 3]
    """The smallest rotation taking the cameras' average up direction (-y, as image rows grow
    downwards) to +z. Identity when the cameras disagree too much to define one."""
    up = -camera_to_worlds[:, :, 1].mean(axis=0)  # [3]
    if np.linalg.norm(up) < 1e-3:
        return np.eye(3)
    return rotation_between(up / np.linalg.norm(up), np.array([0.0, 0.0, 1.0]))


def rotation_between(source: np.ndarray, target: np.ndarray) -> np.ndarray:  # [3], [3] unit -> [3, 3]
    """Rodrigues: the rotation about source x target taking source to target."""
    axis = np.cross(source, target)
    sine, cosine = np.linalg.norm(axis), float(source @ target)
    if sine < 1e-12:
        if cosine > 0:
            return np.eye(3)
        helper = np.eye(3)[np.argmin(np.abs(source))]  # opposite vectors: half turn about any
        axis = np.cross(source, helper)  # axis perpendicular to them
        return 2.0 * np.outer(axis, axis) / (axis @ axis) - np.eye(3)
    axis /= sine
    skew = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    angle = np.arctan2(sine, cosine)
    return np.eye(3) + np.sin(angle) * skew + (1 - np.cos(angle)) * skew @ skew
