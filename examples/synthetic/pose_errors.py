"""How close a reconstruction's camera poses are to a scene's true ones (truth/sparse/0).

The reconstruction is in its own frame, so it is first brought to the true one by a similarity
(scale, rotation, translation): robustly, since a wrongly posed photo must not pull the others
off. A RANSAC alignment of the camera centres (pycolmap) picks the photos that agree; the
similarity is then refit on them, its rotation from the cameras' orientations and its scale and
translation from their centres, twice, each time on the photos within INLIER_CENTER of the
width and INLIER_ROTATION degrees. Every posed photo's errors are measured after that.
"""

from dataclasses import dataclass
from typing import Optional, Tuple

import cv2  # noqa: F401  (import cv2 before pycolmap, or PNG writes can crash with pycolmap 4.2.1)
import numpy as np
import pycolmap

INLIER_CENTER = 0.02  # fraction of the building's width
INLIER_ROTATION = 3.0  # degrees


@dataclass
class PoseErrors:
    """Per photo of the true model: rotation error (degrees) and centre error (fraction of the
    building's width) after the alignment; NaN for photos the reconstruction did not pose."""

    names: list
    rotation_deg: np.ndarray  # [num_photos]
    center: np.ndarray  # [num_photos]
    similarity: Optional[Tuple[float, np.ndarray, np.ndarray]] = None  # (scale, rotation [3, 3], translation [3]) to the true frame

    def to_true_frame(self, points: np.ndarray) -> np.ndarray:
        """points [n, 3] of the reconstruction's frame in the true one (a mesh's vertices, say)."""
        scale, rotation, translation = self.similarity
        return scale * points @ rotation.T + translation

    def accurate(self, max_rotation_deg=1.0, max_center=0.01):
        """bool [num_photos]: posed within both limits."""
        with np.errstate(invalid="ignore"):
            return (self.rotation_deg < max_rotation_deg) & (self.center < max_center)

    def summary(self, max_rotation_deg=1.0, max_center=0.01):
        posed = np.isfinite(self.rotation_deg)
        rotation, center = self.rotation_deg[posed], self.center[posed]
        return {
            "photos": len(self.names), "posed": int(posed.sum()),
            "accurate": int(self.accurate(max_rotation_deg, max_center).sum()),
            "accurate_fraction": float(self.accurate(max_rotation_deg, max_center).mean()),
            "rotation_median_deg": float(np.median(rotation)) if posed.any() else None,
            "rotation_max_deg": float(rotation.max()) if posed.any() else None,
            "center_median_width": float(np.median(center)) if posed.any() else None,
            "center_max_width": float(center.max()) if posed.any() else None,
        }


def camera_poses(reconstruction):
    """{image name: (cam_from_world rotation [3, 3], camera centre [3])} of the posed images."""
    poses = {}
    for image_id in reconstruction.reg_image_ids():
        image = reconstruction.images[image_id]
        cam_from_world = image.cam_from_world()
        poses[image.name] = (cam_from_world.rotation.matrix(), cam_from_world.inverse().translation)
    return poses


def fit_similarity(estimated, true, names):
    """(scale, rotation [3, 3], translation [3]) with true world ~ scale * rotation @ estimated
    world + translation: the rotation that best aligns the orientations (R_true ~ R_estimated
    rotation^T), then scale and translation by least squares on the centres."""
    u, _, vt = np.linalg.svd(sum(true[n][0].T @ estimated[n][0] for n in names))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    source = np.array([rotation @ estimated[n][1] for n in names])
    target = np.array([true[n][1] for n in names])
    source_offsets, target_offsets = source - source.mean(axis=0), target - target.mean(axis=0)
    scale = np.sum(source_offsets * target_offsets) / np.sum(source_offsets ** 2)
    return scale, rotation, target.mean(axis=0) - scale * source.mean(axis=0)


def _errors(estimated, true, names, scale, rotation, translation):
    """Rotation errors (degrees) and centre errors (world units) [len(names)] each."""
    rotations, centers = [], []
    for name in names:
        residual = true[name][0].T @ estimated[name][0] @ rotation.T
        rotations.append(np.degrees(np.arccos(np.clip((np.trace(residual) - 1) / 2, -1.0, 1.0))))
        centers.append(np.linalg.norm(scale * rotation @ estimated[name][1] + translation - true[name][1]))
    return np.array(rotations), np.array(centers)


def pose_errors(reconstruction, truth, width):
    """PoseErrors of `reconstruction` against `truth` (pycolmap.Reconstruction, images matched
    by name), `width`: the building's width in the truth's units."""
    estimated, true = camera_poses(reconstruction), camera_poses(truth)
    names = sorted(true)
    posed = [name for name in names if name in estimated]
    rotation_deg, center = np.full(len(names), np.nan), np.full(len(names), np.nan)
    similarity = None
    if len(posed) >= 3:
        inliers = posed
        ransac = pycolmap.align_reconstructions_via_proj_centers(reconstruction, truth, INLIER_CENTER * width)
        if ransac is not None:
            _, distances = _errors(estimated, true, posed, float(ransac.scale), ransac.rotation.matrix(),
                                   ransac.translation)
            inliers = [name for name, d in zip(posed, distances) if d < INLIER_CENTER * width]
        for _ in range(2):
            similarity = fit_similarity(estimated, true, inliers if len(inliers) >= 3 else posed)
            rotations, distances = _errors(estimated, true, posed, *similarity)
            inliers = [n for n, r, d in zip(posed, rotations, distances)
                       if r < INLIER_ROTATION and d < INLIER_CENTER * width]
        rows = [names.index(name) for name in posed]
        rotation_deg[rows], center[rows] = rotations, distances / width
    return PoseErrors(names, rotation_deg, center, similarity)
