"""NeuralRecon-W's mesh evaluation, as `ns-eval-mesh --protocol neuralrecon-w` runs it.

Their procedure (Sun et al. 2022, utils/eval_mesh.py, utils/eval_utils.py and
scripts/eval_pipeline.sh of zju3dv/NeuralRecon-W), on a prediction in the SfM frame and a gt in
its own metric frame (a LiDAR scan), with the scene's config.yaml:

1. gt: its points inside the axis-aligned `eval_bbx` (bounds included, as Open3D's crop). A gt
   mesh (not in their benchmark) becomes points first: its part inside the box, cut exactly,
   sampled uniformly with `gt_mesh_samples` points.
2. Prediction: vertices mapped by `sfm2gt` (scale included) into the gt frame, the faces whose
   three corners lie in the box kept (Open3D's mesh crop), then sampled uniformly over their
   area with as many points as the cropped gt has.
3. Optionally the SfM crop (sfm_crop.py): both point sets reduced to the voxels that hold
   well-tracked SfM points.
4. Nearest-neighbour distances both ways between the two point sets (KD-tree): precision(t) =
   % of prediction points closer than t to a gt point, recall(t) = % of gt points closer than t
   to a prediction point (strictly closer, as theirs), F1 = 2PR / (P + R); t in gt units.
5. AUC (the paper's "All" column): the mean of each curve over the thresholds
   np.arange(start, stop, step), by default 0.01, 0.02, ..., 0.99 m, the range their
   eval_pipeline.sh scores Brandenburg Gate at; docs/heritage_recon.md says why.

Not done here: their visibility filter of the prediction (utils/reproj_filter.py keeps the
vertices a training camera sees, with an OpenGL renderer).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from cpast_studio.evaluation.crop_region import CropBox, crop_mesh
from cpast_studio.evaluation.mesh_metrics import precision_recall_f1, sample_surface
from cpast_studio.evaluation.scene_config import SceneConfig
from cpast_studio.evaluation.sfm_crop import read_sfm_points, voxel_mask, well_tracked
from cpast_studio.utils.errors import CpastUserError


@dataclass
class SfmCropSpec:
    anchors: np.ndarray  # [k, 3], gt frame: the well-tracked SfM points
    voxel_size: float  # gt units
    description: dict  # what they are, for the JSON


def sfm_crop_spec(
    model_folder: Path, scene: SceneConfig, min_track_length: Optional[int], max_error: float, voxel_size: Optional[float]
) -> SfmCropSpec:
    """The SfM crop's anchors in the gt frame. Unset, the track length is config.yaml's
    min_track_length and the voxel config.yaml's voxel_size (SfM units) in gt units."""
    purpose = "for --sfm-crop, or give it with --sfm-crop-{}"
    if min_track_length is None:
        min_track_length = scene.require("min_track_length", purpose.format("track-length"))
    if voxel_size is None:
        voxel_size = scene.require("voxel_size", purpose.format("voxel-size")) * scene.sfm_to_gt_scale
    anchors = scene.sfm_to_gt(well_tracked(read_sfm_points(model_folder), min_track_length, max_error))
    if len(anchors) == 0:
        raise CpastUserError(f"{model_folder}: no SfM point seen by more than {min_track_length} images "
                             f"with an error under {max_error} px: nothing to crop to")
    description = {"model": str(model_folder), "min_track_length": int(min_track_length), "max_error": float(max_error)}
    return SfmCropSpec(anchors, float(voxel_size), description)


def load_gt_points(path: Path, box: np.ndarray, gt_mesh_samples: int, seed: int) -> Tuple[np.ndarray, dict]:
    """The gt's points [n, 3] inside box [2, 3] (step 1) and what they are, for the JSON."""
    path = Path(path)
    if not path.is_file():
        raise CpastUserError(f"{path}: no such file")
    try:
        geometry = trimesh.load(path, process=False)
    except Exception as error:  # trimesh raises anything from ValueError to KeyError on bad files
        reason = (str(error).splitlines() or [""])[0]
        raise CpastUserError(f"{path}: cannot read a point cloud or mesh ({type(error).__name__}: {reason})") from error
    if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
        crop = CropBox(np.r_[np.c_[np.eye(3), -(box[0] + box[1]) / 2], [[0, 0, 0, 1]]], (box[1] - box[0]) / 2, 0.0, "eval_bbx")
        inside = crop_mesh(geometry, crop, 0.0, "ground-truth")
        points = sample_surface(inside, gt_mesh_samples, seed).points
        return points, {"kind": "mesh", "points_in_box": len(points), "area_in_box": float(inside.area)}
    vertices = np.asarray(getattr(geometry, "vertices", np.zeros((0, 3))), dtype=np.float64)
    if len(vertices) == 0:
        raise CpastUserError(f"{path}: no points in it")
    points = vertices[in_box(vertices, box)]
    if len(points) == 0:
        raise CpastUserError(f"{path}: none of its {len(vertices)} points is inside eval_bbx: is it in the gt frame?")
    return points, {"kind": "point cloud", "points": len(vertices), "points_in_box": len(points)}


def in_box(points: np.ndarray, box: np.ndarray) -> np.ndarray:  # [n, 3], [2, 3] -> [n] bool
    return np.all((points >= box[0]) & (points <= box[1]), axis=1)


def pred_in_box(pred: trimesh.Trimesh, scene: SceneConfig, box: np.ndarray) -> Optional[trimesh.Trimesh]:
    """The prediction in the gt frame, faces with all three corners in the box (step 2); None if none."""
    vertices = scene.sfm_to_gt(pred.vertices)  # [v, 3]
    keep = in_box(vertices, box)[pred.faces].all(axis=1)  # [f]
    if not keep.any():
        return None
    return trimesh.Trimesh(vertices, pred.faces[keep], process=False)


def distances_within(sources: np.ndarray, targets: np.ndarray, cap: float) -> np.ndarray:
    """[n]: distance of each source point to its nearest target point, inf beyond `cap`."""
    if len(targets) == 0:
        return np.full(len(sources), np.inf)
    distances, _ = cKDTree(targets).query(sources, k=1, distance_upper_bound=cap, workers=-1)
    return distances


def arange_thresholds(start: float, stop: float, step: float) -> np.ndarray:
    """np.arange(start, stop, step), the form NeuralRecon-W's --threshold takes."""
    if not (0 < start < stop and step > 0):
        raise CpastUserError(f"--auc-thresholds must be START STOP STEP with 0 < START < STOP and STEP > 0, got {start} {stop} {step}")
    return np.arange(start, stop, step)


def strict_scores(pred_distances: np.ndarray, gt_distances: np.ndarray, thresholds: np.ndarray):
    """P, R, F1 in percent counting distances strictly below each threshold (theirs: d < t)."""
    return precision_recall_f1(pred_distances, gt_distances, np.nextafter(thresholds, -np.inf))


def evaluate_neuralrecon_w(
    pred: trimesh.Trimesh, gt_points: np.ndarray, scene: SceneConfig, thresholds: Sequence[float],
    auc_thresholds: Sequence[float], sfm_crop: Optional[SfmCropSpec] = None, seed: int = 0,
) -> dict:
    """Steps 2-5 for `pred` (SfM frame) and the gt's points already cropped to eval_bbx;
    thresholds in gt units, auc_thresholds (start, stop, step) of np.arange."""
    box = scene.require("eval_bbx", "to crop the ground truth and the prediction")
    thresholds = np.asarray(thresholds, dtype=np.float64)
    auc_values = arange_thresholds(*auc_thresholds)
    inside = pred_in_box(pred, scene, box)
    pred_points = np.zeros((0, 3)) if inside is None else sample_surface(inside, len(gt_points), seed).points
    gt_scored, pred_scored = gt_points, pred_points
    if sfm_crop is not None:
        gt_scored = gt_points[voxel_mask(gt_points, sfm_crop.anchors, sfm_crop.voxel_size, box)]
        pred_scored = pred_points[voxel_mask(pred_points, sfm_crop.anchors, sfm_crop.voxel_size, box)]
    cap = float(max(thresholds.max(), auc_values.max()))
    pred_distances = distances_within(pred_scored, gt_scored, cap)  # [n]: precision
    gt_distances = distances_within(gt_scored, pred_scored, cap)  # [m]: recall
    if len(pred_distances) == 0 or len(gt_distances) == 0:
        zeros = np.zeros(len(thresholds))
        precision = recall = f1 = zeros
        auc = {"precision": 0.0, "recall": 0.0, "f1": 0.0}
    else:
        precision, recall, f1 = strict_scores(pred_distances, gt_distances, thresholds)
        curves = strict_scores(pred_distances, gt_distances, auc_values)
        auc = {name: float(curve.mean()) for name, curve in zip(("precision", "recall", "f1"), curves)}
    return {
        "protocol": "neuralrecon-w",
        "thresholds": thresholds.tolist(),
        "precision": precision.tolist(), "recall": recall.tolist(), "f1": f1.tolist(),
        "auc": {**auc, "start": float(auc_thresholds[0]), "stop": float(auc_thresholds[1]), "step": float(auc_thresholds[2]),
                "t_max": float(auc_values.max()), "steps": int(len(auc_values))},
        "eval_bbx": box.tolist(),
        "points": {"gt_in_box": int(len(gt_points)), "pred_samples": int(len(pred_points)),
                   "gt_scored": int(len(gt_scored)), "pred_scored": int(len(pred_scored)),
                   "pred_area_in_box": 0.0 if inside is None else float(inside.area)},
        "sfm_crop": None if sfm_crop is None else {**sfm_crop.description, "voxel_size": sfm_crop.voxel_size,
                                                   "anchors": int(len(sfm_crop.anchors))},
    }
