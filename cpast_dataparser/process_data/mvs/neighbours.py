"""Which photos each photo is matched against, and the depths it searches, from the SfM tracks
(COLMAP's stereo: mvs::Model::GetMaxOverlappingImages and ComputeDepthRanges).

Source photos of a reference photo: those sharing the most sparse points with it whose
triangulation angle (the 75th percentile over the shared points) is at least
`min_triangulation_angle`, most shared points first. The depth range of a photo: the 1st to
99th percentile of its sparse points' depths, widened by 25% at both ends."""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

ANGLE_PERCENTILE = 75
"""COLMAP's: most shared points see the pair at least this wide apart."""
DEPTH_PERCENTILES = (1, 99)
"""COLMAP's: a few wrong sparse points do not stretch the range."""
DEPTH_STRETCH = 0.25
"""COLMAP's: surface beyond the sparse points (ground, roofs) stays in range."""


@dataclass
class Tracks:
    """Sparse points and which views observe them (view positions, not image_ids)."""

    positions: np.ndarray  # [num_points, 3], world frame
    observation_points: np.ndarray  # [num_observations], index into positions
    observation_views: np.ndarray  # [num_observations], view position


def read_tracks(reconstruction, image_ids: List[int]) -> Tracks:
    """The tracks of a pycolmap.Reconstruction, with image_ids mapped to positions in `image_ids`."""
    position_of = {image_id: position for position, image_id in enumerate(image_ids)}
    positions, observation_points, observation_views = [], [], []
    for point in reconstruction.points3D.values():
        views = sorted({position_of[element.image_id] for element in point.track.elements if element.image_id in position_of})
        observation_points.extend([len(positions)] * len(views))
        observation_views.extend(views)
        positions.append(point.xyz)
    return Tracks(np.asarray(positions, dtype=np.float64).reshape(-1, 3), np.asarray(observation_points, dtype=np.int64),
                  np.asarray(observation_views, dtype=np.int64))


def source_views(tracks: Tracks, centers: np.ndarray, max_sources: int, min_triangulation_angle: float) -> List[List[int]]:
    """Per view, the positions of its source views (at most `max_sources`); `centers` [num_views,
    3] are the camera centers, the angle is in degrees."""
    num_views = len(centers)
    shared, angles = _shared_points_and_angles(tracks, centers)
    sources = []
    for view in range(num_views):
        candidates = np.flatnonzero((shared[view] > 0) & (angles[view] >= np.radians(min_triangulation_angle)))
        ranked = candidates[np.argsort(-shared[view, candidates], kind="stable")]
        sources.append([int(v) for v in ranked[:max_sources]])
    return sources


def depth_ranges(tracks: Tracks, cam_from_worlds: np.ndarray) -> List[Tuple[float, float]]:
    """(min, max) depth per view ([num_views, 3, 4] poses); (0, 0) for a view without points."""
    ranges = []
    for view, pose in enumerate(cam_from_worlds):
        points = tracks.positions[tracks.observation_points[tracks.observation_views == view]]
        depths = points @ pose[2, :3] + pose[2, 3]
        depths = depths[depths > 0]
        if len(depths) == 0:
            ranges.append((0.0, 0.0))
            continue
        low, high = np.percentile(depths, DEPTH_PERCENTILES)
        ranges.append((float(low * (1 - DEPTH_STRETCH)), float(high * (1 + DEPTH_STRETCH))))
    return ranges


def _shared_points_and_angles(tracks: Tracks, centers: np.ndarray):
    """shared [V, V] counts and angles [V, V] (radians, ANGLE_PERCENTILE over the shared points)."""
    num_views = len(centers)
    order = np.argsort(tracks.observation_points, kind="stable")
    points, views = tracks.observation_points[order], tracks.observation_views[order]
    starts = np.flatnonzero(np.r_[True, points[1:] != points[:-1]])
    pair_rows, pair_angles = [], []
    for start, end in zip(starts, np.r_[starts[1:], len(points)]):
        track = views[start:end]
        if len(track) < 2:
            continue
        first, second = np.triu_indices(len(track), 1)
        rays = centers[track] - tracks.positions[points[start]]  # [t, 3]
        rays /= np.linalg.norm(rays, axis=1, keepdims=True)
        pair_rows.append(track[first] * num_views + track[second])
        pair_angles.append(np.arccos(np.clip(np.sum(rays[first] * rays[second], axis=1), -1.0, 1.0)))
    shared = np.zeros((num_views, num_views), dtype=np.int64)
    angles = np.zeros((num_views, num_views))
    if not pair_rows:
        return shared, angles
    pairs, pair_angle = np.concatenate(pair_rows), np.concatenate(pair_angles)
    order = np.argsort(pairs, kind="stable")
    pairs, pair_angle = pairs[order], pair_angle[order]
    unique, starts, counts = np.unique(pairs, return_index=True, return_counts=True)
    for pair, start, count in zip(unique, starts, counts):
        first, second = divmod(int(pair), num_views)
        angle = np.percentile(pair_angle[start:start + count], ANGLE_PERCENTILE)
        shared[first, second] = shared[second, first] = count
        angles[first, second] = angles[second, first] = angle
    return shared, angles
