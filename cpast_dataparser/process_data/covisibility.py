"""What a model says two posed photos should both see, against the matches that confirm it: a
block of photos posed onto another side of a symmetric building overlaps the photos there in
the model, but their matches, where they have any, disagree with it (the missing correspondences
of Zach et al. 2010 and Heinly et al. 2014); a side that no other photo sees overlaps nothing."""

from __future__ import annotations

from typing import Dict, Set

import numpy as np

MAX_VIEW_ANGLE_DEG = 40.0
"""A sparse point counts as seen by a second photo only from within this of the first photo's
ray: beyond it SIFT seldom matches the same spot, so no match is expected."""
MIN_OVERLAP = 0.3
"""Two photos overlap when each sees, in the model, at least this share of the other's sparse points."""
MIN_OVERLAPPING_PAIRS = 5
"""Fewer overlapping pairs with the others cannot tell a misplaced block from one that borders them."""
MIN_CONFIRMED_SHARE = 0.3
"""A block whose overlapping pairs with the others are confirmed by their matches (verified, and
agreeing with the model) less often than this is posed onto them: right blocks' were 50-86%,
the wrong blocks' 0-7% (town hall, theater, chapel; docs/sfm.md, 2026-12-24 evening)."""


def observed_points(reconstruction) -> Dict[str, np.ndarray]:
    """{name: the sparse points [n, 3] the registered image observes}."""
    points: Dict[str, list] = {reconstruction.images[i].name: [] for i in reconstruction.reg_image_ids()}
    for point in reconstruction.points3D.values():
        for element in point.track.elements:
            name = reconstruction.images[element.image_id].name
            if name in points:
                points[name].append(point.xyz)
    return {name: np.reshape(xyz, (-1, 3)) for name, xyz in points.items()}


def seen_share(reconstruction, points: np.ndarray, observer: str, viewer: str) -> float:
    """Share of `observer`'s sparse points [n, 3] that `viewer`'s camera sees in the model: in front
    of it, inside its image, and from within MAX_VIEW_ANGLE_DEG of the observer's ray."""
    if len(points) == 0:
        return 0.0
    image = reconstruction.find_image_with_name(viewer)
    camera = reconstruction.cameras[image.camera_id]
    pose = np.asarray(image.cam_from_world().matrix())
    in_camera = points @ pose[:, :3].T + pose[:, 3]  # [n, 3]
    visible = in_camera[:, 2] > 1e-9
    pixels = np.asarray(camera.img_from_cam(in_camera[visible])).reshape(-1, 2)
    visible[visible] = (pixels[:, 0] >= 0) & (pixels[:, 0] < camera.width) & (pixels[:, 1] >= 0) & (pixels[:, 1] < camera.height)
    to_observer = reconstruction.find_image_with_name(observer).projection_center() - points
    to_viewer = image.projection_center() - points
    cosine = np.sum(to_observer * to_viewer, axis=1) / np.maximum(
        np.linalg.norm(to_observer, axis=1) * np.linalg.norm(to_viewer, axis=1), 1e-12)
    return float(np.mean(visible & (cosine > np.cos(np.deg2rad(MAX_VIEW_ANGLE_DEG)))))


def posed_onto_others(reconstruction, block: Set[str], others: Set[str], confirmed: Set[frozenset],
                      points: Dict[str, np.ndarray]) -> bool:
    """Whether the photos of `block` overlap the `others` in the model (MIN_OVERLAP both ways, at
    least MIN_OVERLAPPING_PAIRS pairs) and fewer than MIN_CONFIRMED_SHARE of those pairs are in
    `confirmed` (pair_agreement.confirmed_pairs). `points`: observed_points."""
    overlapping = [frozenset((first, second)) for first in sorted(block) for second in sorted(others)
                   if min(seen_share(reconstruction, points[first], first, second),
                          seen_share(reconstruction, points[second], second, first)) >= MIN_OVERLAP]
    if len(overlapping) < MIN_OVERLAPPING_PAIRS:
        return False
    return sum(pair in confirmed for pair in overlapping) < MIN_CONFIRMED_SHARE * len(overlapping)
