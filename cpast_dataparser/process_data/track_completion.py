"""Longer tracks for a posed model: each sparse point looked for in the posed photos that should see
it but hold no observation of it. A patch around the point's observation in the photo that sees it
from the nearest direction is warped into the other photo by the plane through the point facing
that photo, and matched by normalized cross-correlation a few pixels around the projection.

SIFT finds a spot of a grainy, low-contrast scan again in few photos (4 views a point on the
textured sets), which leaves a shared camera's principal point and the photos with few points
loosely pinned; the model's own projections are right to about a pixel, so a small search finds
the spot where the keypoint detector did not (docs/sfm.md, section "2026-12-24 (late)").
"""

from __future__ import annotations

from typing import Dict, List

import cv2
import numpy as np

from cpast_dataparser.process_data.photos import Photo, read_gray
from cpast_studio.data.image_io import read_mask
from cpast_studio.utils.progress import progress_bar
from cpast_studio.utils.pycolmap_import import pycolmap

ROUNDS = 3
"""Rounds of completion, each followed by a bundle adjustment: the first doubles the observations,
the third adds a seventh of the first's (docs/sfm.md)."""
MAX_VIEW_ANGLE_DEG = 25.0
"""A point is looked for only in photos within this of a photo that observes it, where a patch
warped by a plane still matches: 0-2% of the observations found are more than 4 px off (docs/sfm.md)."""
MIN_NCC = 0.8
"""Normalized cross-correlation a match needs (1: the same patch up to brightness and contrast)."""
PATCH_RADIUS = 6
"""13 x 13 px patches: large enough for low-contrast stone, small enough that a plane fits the surface."""
SEARCH_RADIUS = 3
"""px around the projection: the model explains its own observations to about 1 px."""
BLUR_SIGMA = 1.0
"""px of Gaussian smoothing before matching: grain is independent from photo to photo."""
MATCH_BATCH = 1024
"""Points matched at once: their candidate patches take 34 MB ([1024, 49, 169] floats)."""
PATCH_OFFSETS = np.stack(np.meshgrid(np.arange(-PATCH_RADIUS, PATCH_RADIUS + 1),
                                     np.arange(-PATCH_RADIUS, PATCH_RADIUS + 1)), -1).reshape(-1, 2).astype(np.float64)  # [K, 2]
SEARCH_OFFSETS = np.stack(np.meshgrid(np.arange(-SEARCH_RADIUS, SEARCH_RADIUS + 1),
                                      np.arange(-SEARCH_RADIUS, SEARCH_RADIUS + 1)), -1).reshape(-1, 2).astype(np.float64)  # [S, 2]


def add_observations(model, photos: Dict[str, Photo]) -> int:
    """One round: adds to `model`, in place, the observations found; returns how many. `photos`:
    by COLMAP image name (their files and masks)."""
    tracks = _Tracks(model)
    templates = _observation_patches(model, tracks, photos)  # [num_observations, K]
    found = []
    for image_id in progress_bar(model.reg_image_ids(), "completing tracks", unit="photo"):
        found += _find_in_photo(model, tracks, templates, image_id, photos[model.images[image_id].name])
    for point3D_id, image_id, xy in found:
        image = model.images[image_id]
        image.points2D.append(pycolmap.Point2D(xy))
        model.add_observation(point3D_id, pycolmap.TrackElement(image_id, len(image.points2D) - 1))
    return len(found)


class _Tracks:
    """The model's observations as flat arrays, in point order."""

    def __init__(self, model):
        self.point_ids = np.array(sorted(model.points3D), dtype=np.int64)  # [P]
        self.xyz = np.array([model.points3D[i].xyz for i in self.point_ids]).reshape(-1, 3)  # [P, 3]
        rows = [(index, element.image_id, *model.images[element.image_id].points2D[element.point2D_idx].xy)
                for index, point_id in enumerate(self.point_ids) for element in model.points3D[point_id].track.elements]
        table = np.array(rows, dtype=np.float64).reshape(-1, 4)
        self.point = table[:, 0].astype(np.int64)  # [O] index into point_ids
        self.image = table[:, 1].astype(np.int64)  # [O] image id
        self.xy = table[:, 2:]  # [O, 2]
        centres = {image_id: model.images[image_id].projection_center() for image_id in model.reg_image_ids()}
        to_camera = np.array([centres[image_id] for image_id in self.image]).reshape(-1, 3) - self.xyz[self.point]
        self.direction = to_camera / np.linalg.norm(to_camera, axis=1, keepdims=True)  # [O, 3] point -> observing camera


def _smoothed_gray(photo: Photo) -> np.ndarray:
    return cv2.GaussianBlur(read_gray(photo).astype(np.float32), (0, 0), BLUR_SIGMA)  # [H, W]


def _sample(image: np.ndarray, pixels: np.ndarray) -> np.ndarray:
    """Bilinear samples of `image` at pixels [..., 2] (x, y; pixel centres at integers, as OpenCV's)."""
    flat = pixels.reshape(-1, 2).astype(np.float32)
    width = 1024  # cv2.remap takes maps of fewer than 32767 rows
    rows = -(-len(flat) // width)
    padded = np.zeros((rows * width, 2), np.float32)
    padded[:len(flat)] = flat
    padded = padded.reshape(rows, width, 2)
    values = cv2.remap(image, padded[..., 0].copy(), padded[..., 1].copy(), cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return values.reshape(-1)[:len(flat)].reshape(pixels.shape[:-1])


def _normalized(patches: np.ndarray) -> np.ndarray:
    """patches [..., K] to zero mean and unit length: their dot product is the NCC."""
    centred = patches - patches.mean(axis=-1, keepdims=True)
    return centred / np.maximum(np.linalg.norm(centred, axis=-1, keepdims=True), 1e-6)


def _observation_patches(model, tracks: _Tracks, photos: Dict[str, Photo]) -> np.ndarray:
    """The normalized patch [O, K] around every observation, in its own photo. COLMAP's pixel
    centres are at +0.5, OpenCV's at integers: the samples are shifted by 0.5."""
    patches = np.zeros((len(tracks.xy), len(PATCH_OFFSETS)), np.float16)  # half: a large set's patches stay in memory
    for image_id in model.reg_image_ids():
        rows = np.flatnonzero(tracks.image == image_id)
        if len(rows) == 0:
            continue
        gray = _smoothed_gray(photos[model.images[image_id].name])
        patches[rows] = _normalized(_sample(gray, tracks.xy[rows, None] + PATCH_OFFSETS[None] - 0.5))
    return patches


def _find_in_photo(model, tracks: _Tracks, templates: np.ndarray, image_id: int, photo: Photo) -> List:
    """[(point3D_id, image_id, xy)] of the points that photo `image_id` should see and does not observe."""
    image = model.images[image_id]
    camera = model.cameras[image.camera_id]
    pose = np.asarray(image.cam_from_world().matrix())
    in_camera = tracks.xyz @ pose[:, :3].T + pose[:, 3]  # [P, 3]
    candidate = in_camera[:, 2] > 1e-9
    candidate[tracks.point[tracks.image == image_id]] = False  # observed already
    pixels = np.asarray(camera.img_from_cam(in_camera[candidate])).reshape(-1, 2)
    candidate[candidate] = (pixels[:, 0] >= 0) & (pixels[:, 1] >= 0) & (pixels[:, 0] < camera.width) & (pixels[:, 1] < camera.height)
    rows = np.flatnonzero(candidate[tracks.point])  # the candidates' observations, in point order
    if len(rows) == 0:
        return []
    to_camera = image.projection_center() - tracks.xyz[tracks.point[rows]]
    cosine = np.sum(tracks.direction[rows] * to_camera, axis=1) / np.linalg.norm(to_camera, axis=1)
    # the reference of each point: its observation whose ray is nearest this photo's
    order = np.lexsort((-cosine, tracks.point[rows]))
    points = tracks.point[rows][order]
    best = order[np.r_[True, points[1:] != points[:-1]]]
    references = rows[best[cosine[best] >= np.cos(np.deg2rad(MAX_VIEW_ANGLE_DEG))]]
    if len(references) == 0:
        return []
    gray = _smoothed_gray(photo)
    keep = read_mask(photo.mask) if photo.mask is not None else None  # [H, W] bool
    found = []
    for reference_id in np.unique(tracks.image[references]):
        from_reference = references[tracks.image[references] == reference_id]
        for start in range(0, len(from_reference), MATCH_BATCH):
            found += _match(model, tracks, templates, from_reference[start:start + MATCH_BATCH], reference_id, image_id, gray, keep)
    return found


def _match(model, tracks: _Tracks, templates: np.ndarray, references: np.ndarray, reference_id: int, image_id: int,
           gray: np.ndarray, keep) -> List:
    """Matches of the observations `references` (indices, all in photo `reference_id`) in photo `image_id`."""
    reference, image = model.images[reference_id], model.images[image_id]
    reference_camera, camera = model.cameras[reference.camera_id], model.cameras[image.camera_id]
    points = tracks.xyz[tracks.point[references]]  # [n, 3]
    samples = tracks.xy[references, None] + PATCH_OFFSETS[None]  # [n, K, 2] in the reference photo
    rays = np.asarray(reference_camera.cam_from_img(samples.reshape(-1, 2))).reshape(len(references), -1, 2)
    reference_pose = np.asarray(reference.cam_from_world().matrix())
    directions = np.concatenate([rays, np.ones_like(rays[..., :1])], -1) @ reference_pose[:, :3]  # [n, K, 3] world
    centre = reference.projection_center()
    normals = centre - points  # the plane through each point, facing the reference photo
    depth = np.sum((points - centre) * normals, axis=1)[:, None] / np.sum(directions * normals[:, None], axis=2)  # [n, K]
    on_plane = centre + depth[..., None] * directions  # [n, K, 3]
    pose = np.asarray(image.cam_from_world().matrix())
    in_camera = on_plane @ pose[:, :3].T + pose[:, 3]
    in_front = np.all(in_camera[..., 2] > 1e-9, axis=1)
    warped = np.full(samples.shape, np.nan)
    warped[in_front] = np.asarray(camera.img_from_cam(in_camera[in_front].reshape(-1, 3))).reshape(-1, len(PATCH_OFFSETS), 2)
    margin = SEARCH_RADIUS + 1
    inside = in_front & np.all((warped[..., 0] >= margin) & (warped[..., 1] >= margin) & (warped[..., 0] <= camera.width - margin)
                               & (warped[..., 1] <= camera.height - margin), axis=1)
    references, warped = references[inside], warped[inside]
    if len(references) == 0:
        return []
    candidates = _normalized(_sample(gray, warped[:, None] + SEARCH_OFFSETS[None, :, None] - 0.5))  # [n, S, K]
    ncc = np.einsum("nsk,nk->ns", candidates, templates[references].astype(np.float32))  # [n, S]
    best = ncc.argmax(axis=1)
    centre_sample = len(PATCH_OFFSETS) // 2
    found = []
    for row, observation in enumerate(references):
        offset = SEARCH_OFFSETS[best[row]]
        if ncc[row, best[row]] < MIN_NCC or np.abs(offset).max() >= SEARCH_RADIUS:
            continue  # no match, or the best lies at the edge of the search: not a peak
        xy = warped[row, centre_sample] + offset + _subpixel_peak(ncc[row], best[row])
        if keep is not None and not keep[int(xy[1]), int(xy[0])]:
            continue  # on a masked person or car
        found.append((int(tracks.point_ids[tracks.point[observation]]), image_id, xy))
    return found


def _subpixel_peak(scores: np.ndarray, best: int) -> np.ndarray:
    """Offset (dx, dy) of the NCC peak from the grid's best cell, by a parabola through it and its neighbours."""
    side = 2 * SEARCH_RADIUS + 1
    grid = scores.reshape(side, side)
    row, column = divmod(best, side)

    def vertex(before: float, at: float, after: float) -> float:
        curvature = before - 2 * at + after
        return float(np.clip(0.5 * (before - after) / curvature, -0.5, 0.5)) if curvature < 0 else 0.0

    return np.array([vertex(grid[row, column - 1], grid[row, column], grid[row, column + 1]),
                     vertex(grid[row - 1, column], grid[row, column], grid[row + 1, column])])
