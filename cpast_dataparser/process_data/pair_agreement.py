"""How well a model explains the photo pairs matching verified: the checks that catch a photo
posed at the wrong place (a mirrored or shifted view of a repetitive facade), or a group of them
posed wrong as a block, which their own reprojection errors do not show, as BA fitted them to
the matches they were registered with."""

from __future__ import annotations

from pathlib import Path
from typing import Dict, List, Set, Tuple

import numpy as np

from cpast_studio.utils.pycolmap_import import pycolmap

AGREEMENT_ERROR_PX = 4.0
"""A verified match agrees with the model when its Sampson error under the model's two cameras
is below this (COLMAP's geometric verification threshold)."""
MIN_PAIR_INLIERS = 30
"""Pairs with fewer verified matches are too weak to judge a pose by: with SIFT's looser ratio test
most weak pairs are wrong (one window over), and a right pose disagrees with them (docs/sfm.md)."""


def verified_pairs(database: Path):
    """[(name 1, name 2, keypoints 1 [n, 2], keypoints 2 [n, 2])] of the verified pairs: the pixel
    positions of their inlier matches."""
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
        if len(matches):
            first, second = pycolmap.pair_id_to_image_pair(pair_id)
            pairs.append((names[first], names[second], keypoints[first][matches[:, 0]], keypoints[second][matches[:, 1]]))
    return pairs


def pair_agreement(reconstruction, pairs, min_inliers: int = MIN_PAIR_INLIERS) -> Dict[Tuple[str, str], Tuple[int, int]]:
    """{(name 1, name 2): (agreeing matches, matches)} of the pairs of at least min_inliers
    matches between registered images: how many of the pair's verified matches the model's poses
    and cameras agree with."""
    images = {reconstruction.images[i].name: reconstruction.images[i] for i in reconstruction.reg_image_ids()}
    counts = {}
    for first, second, points_first, points_second in pairs:
        if first in images and second in images and len(points_first) >= min_inliers:
            errors = _sampson_error_px(reconstruction, images[first], images[second], points_first, points_second)
            counts[(first, second)] = (int((errors < AGREEMENT_ERROR_PX).sum()), len(points_first))
    return counts


def image_agreement(reconstruction, pairs) -> Dict[str, float]:
    """{name: share of the verified matches of this registered image's strong pairs (pair_agreement)
    that the model agrees with}; images without such pairs are left out."""
    return shares_by_image(pair_agreement(reconstruction, pairs))


def shares_by_image(counts: Dict[Tuple[str, str], Tuple[int, int]]) -> Dict[str, float]:
    """image_agreement from pair_agreement's counts."""
    agreeing, total = {}, {}
    for names, (agree, matches) in counts.items():
        for name in names:
            agreeing[name] = agreeing.get(name, 0) + agree
            total[name] = total.get(name, 0) + matches
    return {name: agreeing[name] / total[name] for name in total}


def strong_pairs(counts: Dict[Tuple[str, str], Tuple[int, int]]) -> Dict[Tuple[str, str], Tuple[int, int]]:
    """The pairs of pair_agreement's counts with at least MIN_PAIR_INLIERS matches."""
    return {names: count for names, count in counts.items() if count[1] >= MIN_PAIR_INLIERS}


def agreeing_links(reconstruction, counts: Dict[Tuple[str, str], Tuple[int, int]], min_share: float) -> Dict[str, Set[str]]:
    """{name: the names linked to it} of the registered images: two are linked by a strong pair
    of `counts` (pair_agreement's) whose matches the model agrees with (at least min_share of them)."""
    links = {reconstruction.images[i].name: set() for i in reconstruction.reg_image_ids()}
    for (first, second), (agree, matches) in strong_pairs(counts).items():
        if agree >= min_share * matches:
            links[first].add(second)
            links[second].add(first)
    return links


def linked_groups(links: Dict[str, Set[str]]) -> List[Set[str]]:
    """The images of agreeing_links in groups linked to each other, largest first; an image without
    a link is a group alone."""
    groups, grouped = [], set()
    for start in links:
        if start not in grouped:
            groups.append(_linked_to(start, links))
            grouped |= groups[-1]
    return sorted(groups, key=len, reverse=True)


def blocks_hanging_on_one_photo(links: Dict[str, Set[str]]) -> List[Set[str]]:
    """The parts of `links` (one linked group) of more than one image that are linked to the rest
    only through one image (a cut vertex of the graph; a single link is such a tie too): photos
    posed as a block. Without that image, every part but the largest is one. A single image is no
    block."""
    blocks = []
    for hinge in links:
        rest = {name: linked - {hinge} for name, linked in links.items() if name != hinge}
        parts = linked_groups(rest)
        blocks += [part for part in parts[1:] if len(part) > 1 and part not in blocks]
    return blocks


def confirmed_pairs(counts: Dict[Tuple[str, str], Tuple[int, int]], min_share: float) -> Set[frozenset]:
    """The pairs of `counts` (pair_agreement's of every verified pair, weak ones too) whose matches
    the model agrees with (at least min_share of them), each a frozenset of two names."""
    return {frozenset(names) for names, (agree, matches) in counts.items() if agree >= min_share * matches}


def _linked_to(start: str, links: Dict[str, Set[str]]) -> Set[str]:
    """The images reachable from `start` through `links`."""
    group, frontier = {start}, [start]
    while frontier:
        for linked in links[frontier.pop()] - group:
            group.add(linked)
            frontier.append(linked)
    return group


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
