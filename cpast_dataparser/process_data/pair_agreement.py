"""How well a model explains the photo pairs matching verified: the check that catches a photo
posed at the wrong place (a mirrored or shifted view of a repetitive facade), which its own
reprojection errors do not show, as BA fitted it to the few matches it was registered with."""

from __future__ import annotations

from pathlib import Path
from typing import Dict

import numpy as np

from cpast_studio.utils.pycolmap_import import pycolmap

AGREEMENT_ERROR_PX = 4.0
"""A verified match agrees with the model when its Sampson error under the model's two cameras
is below this (COLMAP's geometric verification threshold)."""
MIN_PAIR_INLIERS = 15
"""Pairs with fewer verified matches are too weak to judge a pose by (COLMAP's min_num_matches)."""


def verified_pairs(database: Path):
    """[(name 1, name 2, keypoints 1 [n, 2], keypoints 2 [n, 2])] of the pairs with at least
    MIN_PAIR_INLIERS verified matches: the pixel positions of their inlier matches."""
    database_handle = pycolmap.Database.open(str(database))
    try:
        names = {image.image_id: image.name for image in database_handle.read_all_images()}
        keypoints = {image_id: database_handle.read_keypoints(image_id)[:, :2] for image_id in names}
        pair_ids, geometries = database_handle.read_two_view_geometries()
    finally:
        database_handle.close()
    pairs = []
    for pair_id, geometry in zip(pair_ids, geometries):
        matches = geometry.inlier_matches  # [n, 2] keypoint indices
        if len(matches) >= MIN_PAIR_INLIERS:
            first, second = pycolmap.pair_id_to_image_pair(pair_id)
            pairs.append((names[first], names[second], keypoints[first][matches[:, 0]], keypoints[second][matches[:, 1]]))
    return pairs


def image_agreement(reconstruction, pairs) -> Dict[str, float]:
    """{name: share of the verified matches between this registered image and the other
    registered ones that the model's poses and cameras agree with}, weighted by matches; images
    without such pairs are left out."""
    images = {reconstruction.images[i].name: reconstruction.images[i] for i in reconstruction.reg_image_ids()}
    agreeing, total = {}, {}
    for first, second, points_first, points_second in pairs:
        if first not in images or second not in images:
            continue
        agree = int((_sampson_error_px(reconstruction, images[first], images[second], points_first, points_second)
                     < AGREEMENT_ERROR_PX).sum())
        for name in (first, second):
            agreeing[name] = agreeing.get(name, 0) + agree
            total[name] = total.get(name, 0) + len(points_first)
    return {name: agreeing[name] / total[name] for name in total}


def _sampson_error_px(reconstruction, first, second, points_first, points_second) -> np.ndarray:
    """Sampson error [n] of matches (pixels [n, 2] each) under the essential matrix of the two
    posed images, in pixels of their mean focal length."""
    camera_first, camera_second = reconstruction.cameras[first.camera_id], reconstruction.cameras[second.camera_id]
    rays_first = np.c_[camera_first.cam_from_img(points_first.astype(np.float64)), np.ones(len(points_first))]
    rays_second = np.c_[camera_second.cam_from_img(points_second.astype(np.float64)), np.ones(len(points_second))]
    relative = second.cam_from_world() * first.cam_from_world().inverse()
    t = relative.translation / max(np.linalg.norm(relative.translation), 1e-12)
    essential = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ relative.rotation.matrix()
    epipolar_first, epipolar_second = rays_first @ essential.T, rays_second @ essential  # [n, 3] each
    numerator = np.sum(rays_second * epipolar_first, axis=1) ** 2
    denominator = epipolar_first[:, 0] ** 2 + epipolar_first[:, 1] ** 2 + epipolar_second[:, 0] ** 2 + epipolar_second[:, 1] ** 2
    focal = np.sqrt(camera_first.mean_focal_length() * camera_second.mean_focal_length())
    return np.sqrt(numerator / np.maximum(denominator, 1e-30)) * focal
