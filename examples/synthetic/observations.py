"""What the photos see: surface samples, per-image visibility, and the
COLMAP-like sparse tracks and fused dense cloud built from them.

Surface points are found the way MVS finds them: by casting rays through
random pixels of random photos, so every point is on a visible part of the
ground-truth surface. A point is visible in a photo when it projects inside
the image (through the camera's distortion), faces the camera, and the ray
from the camera centre reaches it before any building part or that photo's
occluders.
"""

from dataclasses import dataclass

import numpy as np

from .primitives import cast_rays

VISIBILITY_TOLERANCE = 0.02  # metres: a point counts as visible if the first hit is within this of it


def sample_surface_points(rng, views, solids, occluders_by_view, num_points, min_cos):
    """Points [num, 3] and normals [num, 3] on surfaces seen through random pixels of the views."""
    per_view = int(np.ceil(num_points / len(views)))
    points, normals = [], []
    for view, occluders in zip(views, occluders_by_view):
        pixels = rng.uniform([0, 0], [view.width, view.height], size=(3 * per_view, 2))
        origins, dirs = view.rays_through(pixels)
        t, solid_index, hit_normals = cast_rays(list(solids) + list(occluders), origins, dirs)
        on_ground_truth = (solid_index >= 0) & (solid_index < len(solids))
        facing = -np.sum(hit_normals * dirs, axis=1) >= min_cos
        rows = np.flatnonzero(on_ground_truth & facing)[:per_view]
        points.append(origins[rows] + t[rows, None] * dirs[rows])
        normals.append(hit_normals[rows])
    points, normals = np.concatenate(points), np.concatenate(normals)
    order = rng.permutation(len(points))[:num_points]
    return points[order], normals[order]


def visibility(views, solids, occluders_by_view, points, normals, margin, min_cos):
    """visible [num_points, num_views] (bool) and image points [num_points, num_views, 2]."""
    visible = np.zeros((len(points), len(views)), dtype=bool)
    pixels = np.zeros((len(points), len(views), 2))
    for v, (view, occluders) in enumerate(zip(views, occluders_by_view)):
        projected, inside = view.project(points, margin)
        to_camera = view.center - points  # [num_points, 3]
        distance = np.linalg.norm(to_camera, axis=1)
        facing = np.sum(normals * to_camera, axis=1) >= min_cos * distance
        candidates = np.flatnonzero(inside & facing)
        origins = np.broadcast_to(view.center, (len(candidates), 3)).copy()
        dirs = -to_camera[candidates] / distance[candidates, None]
        first_hit, _, _ = cast_rays(list(solids) + list(occluders), origins, dirs)
        visible[candidates, v] = first_hit >= distance[candidates] - VISIBILITY_TOLERANCE
        pixels[:, v] = projected
    return visible, pixels


def sample_photo_colors(photos, pixels, visible):
    """Mean RGB [num_points, 3] of the photos at the points' image positions (grey photos give grey)."""
    total = np.zeros((len(pixels), 3))
    for v, photo in enumerate(photos):
        rows = np.flatnonzero(visible[:, v])
        rgb = photo if photo.ndim == 3 else photo[..., None].repeat(3, axis=2)
        x = np.clip(pixels[rows, v, 0].astype(int), 0, rgb.shape[1] - 1)
        y = np.clip(pixels[rows, v, 1].astype(int), 0, rgb.shape[0] - 1)
        total[rows] += rgb[y, x]
    return np.round(total / np.maximum(visible.sum(axis=1), 1)[:, None]).astype(np.uint8)


def floating_outliers(rng, views, bounds, count, min_views=2, max_views=4, margin=2.0):
    """Points [count, 3] floating in the building's box, each with 2-4 photos it projects into."""
    lo, hi = bounds
    points, view_lists = [], []
    while len(points) < count:
        candidate = rng.uniform(lo, hi)
        seen_by = [v for v, view in enumerate(views) if view.project(candidate[None], margin)[1][0]]
        if len(seen_by) < min_views:
            continue
        num = int(rng.integers(min_views, min(max_views, len(seen_by)) + 1))
        points.append(candidate)
        view_lists.append(np.sort(rng.choice(seen_by, num, replace=False)))
    return np.array(points).reshape(-1, 3), view_lists


@dataclass
class DenseCloud:
    """Local-frame points [num, 3], normals [num, 3], colours uint8 [num, 3], visible view indices per point."""

    points: np.ndarray
    normals: np.ndarray
    colors: np.ndarray
    view_lists: list


def dense_cloud(rng, views, solids, occluders_by_view, photos, num_points, noise_std, outlier_fraction, bounds,
                max_views_per_point=10):
    """COLMAP-fusion-like cloud: noisy surface points seen by >= 2 photos, plus a few floaters.

    Like fusion's .vis (the photos that contributed to a point), each point
    lists at most max_views_per_point of the photos that see it.
    """
    num_outliers = int(round(num_points * outlier_fraction))
    points, normals = sample_surface_points(rng, views, solids, occluders_by_view, int(num_points * 1.3), 0.1)
    noisy_points = points + rng.normal(0, noise_std, points.shape)
    visible, pixels = visibility(views, solids, occluders_by_view, points, normals, margin=2.0, min_cos=0.1)
    visible &= np.stack([view.project(noisy_points, margin=0.5)[1] for view in views], axis=1)  # noise kept in frame
    keep = np.flatnonzero(visible.sum(axis=1) >= 2)[: num_points - num_outliers]
    noisy_points, normals, visible, pixels = noisy_points[keep], normals[keep], visible[keep], pixels[keep]
    view_lists = [_at_most(rng, np.flatnonzero(row), max_views_per_point) for row in visible]
    listed = np.zeros_like(visible)
    for row, indices in enumerate(view_lists):
        listed[row, indices] = True
    colors = sample_photo_colors(photos, pixels, listed)
    noisy_normals = normals + rng.normal(0, 0.05, normals.shape)
    noisy_normals /= np.linalg.norm(noisy_normals, axis=1, keepdims=True)

    outliers, outlier_views = floating_outliers(rng, views, bounds, num_outliers)
    outlier_normals = rng.normal(size=outliers.shape)
    outlier_normals /= np.linalg.norm(outlier_normals, axis=1, keepdims=True)
    outlier_colors = rng.integers(40, 220, size=(len(outliers), 1)).repeat(3, axis=1).astype(np.uint8)
    return DenseCloud(
        points=np.concatenate([noisy_points, outliers]),
        normals=np.concatenate([noisy_normals, outlier_normals]),
        colors=np.concatenate([colors, outlier_colors]),
        view_lists=view_lists + outlier_views,
    )


def _at_most(rng, indices, count):
    return indices if len(indices) <= count else np.sort(rng.choice(indices, count, replace=False))


@dataclass
class SparseCloud:
    """Local-frame points [num, 3], colours uint8 [num, 3]; tracks: per point a list of (view index, xy [2])."""

    points: np.ndarray
    colors: np.ndarray
    tracks: list


def sparse_cloud(rng, views, solids, occluders_by_view, photos, num_points, pixel_noise, outlier_fraction, bounds,
                 missed_match_probability=0.25):
    """SfM-like points: exact surface positions observed with clipped Gaussian pixel noise."""
    num_outliers = int(round(num_points * outlier_fraction))
    points, normals = sample_surface_points(rng, views, solids, occluders_by_view, int(num_points * 1.5), 0.25)
    visible, pixels = visibility(views, solids, occluders_by_view, points, normals, margin=2.0, min_cos=0.25)
    matched = visible & (rng.random(visible.shape) > missed_match_probability)
    keep = np.flatnonzero(matched.sum(axis=1) >= 2)[: num_points - num_outliers]
    colors = sample_photo_colors(photos, pixels[keep], matched[keep])
    tracks = [_noisy_track(rng, np.flatnonzero(matched[p]), pixels[p], pixel_noise) for p in keep]

    outliers, outlier_views = floating_outliers(rng, views, bounds, num_outliers, max_views=3)
    for point, view_list in zip(outliers, outlier_views):
        projected = np.array([views[v].project(point[None])[0][0] for v in view_list])
        tracks.append(_noisy_track(rng, view_list, projected, pixel_noise, indexed_by_view=False))
    outlier_colors = rng.integers(40, 220, size=(len(outliers), 1)).repeat(3, axis=1).astype(np.uint8)
    return SparseCloud(np.concatenate([points[keep], outliers]), np.concatenate([colors, outlier_colors]), tracks)


def _noisy_track(rng, view_indices, pixels, pixel_noise, indexed_by_view=True):
    """[(view index, noisy xy [2])]; noise is clipped to +-2 sigma per axis (<= 1.42 px for sigma 0.5)."""
    xy = pixels[view_indices] if indexed_by_view else pixels  # [track_length, 2]
    noise = np.clip(rng.normal(0, pixel_noise, xy.shape), -2 * pixel_noise, 2 * pixel_noise)
    return [(int(v), p) for v, p in zip(view_indices, xy + noise)]
