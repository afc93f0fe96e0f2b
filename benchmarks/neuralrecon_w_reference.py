"""An independent, literal numpy/scipy version of NeuralRecon-W's mesh evaluation, to check
`ns-eval-mesh --protocol neuralrecon-w` against (tests and benchmarks/neuralrecon_w_agreement.py).

It follows their utils/eval_mesh.py + utils/eval_utils.py step by step, in their own terms and
with none of cpast's evaluation code: o3d_load (gt crop with Open3D's inclusive box, prediction
vertices times sfm2gt[:3], Open3D's mesh crop that keeps triangles with three kept vertices,
sample_points_uniformly with as many points as the cropped gt), filtered_sfm + point_crop (their
normalization of the box and voxel quantization, matched here with a Python set instead of Morton
codes), nn_correspondance (a KD-tree) and _compute (strict d < t, P and R floored at 1e-6).
Its samples come from its own generator, so it agrees with ns-eval-mesh up to sampling noise.
"""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Sequence

import cv2  # noqa: F401 - before pycolmap (PNG writes break otherwise)
import numpy as np
import trimesh
import yaml
from scipy.spatial import KDTree


def read_config(path: Path) -> dict:
    with open(path, "r", encoding="utf-8") as file:
        return yaml.load(file, Loader=yaml.FullLoader)


def o3d_crop_points(points: np.ndarray, bbx) -> np.ndarray:
    """Open3D's AxisAlignedBoundingBox crop: min <= p <= max on every axis."""
    low, high = np.array(bbx[0])[:3], np.array(bbx[1])[:3]
    return points[np.all(points >= low, axis=1) & np.all(points <= high, axis=1)]


def open3d_mesh_crop(vertices: np.ndarray, faces: np.ndarray, bbx) -> np.ndarray:
    """Triangles [f, 3, 3] of the mesh whose three vertices lie in the box (TriangleMesh.crop)."""
    low, high = np.array(bbx[0])[:3], np.array(bbx[1])[:3]
    kept = np.all(vertices >= low, axis=1) & np.all(vertices <= high, axis=1)
    return vertices[faces[kept[faces].all(axis=1)]]


def sample_points_uniformly(triangles: np.ndarray, count: int, seed: int) -> np.ndarray:
    """Area-weighted uniform samples, Open3D's way: a triangle by its cumulative area, then
    barycentrics from two uniforms with the square-root trick."""
    rng = np.random.default_rng(seed)
    a, b, c = triangles[:, 0], triangles[:, 1], triangles[:, 2]
    areas = 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)
    cumulative = np.cumsum(areas)
    picks = np.minimum(np.searchsorted(cumulative, rng.uniform(0, cumulative[-1], count)), len(areas) - 1)
    r1, r2 = np.sqrt(rng.uniform(size=count))[:, None], rng.uniform(size=count)[:, None]
    return (1 - r1) * a[picks] + r1 * (1 - r2) * b[picks] + r1 * r2 * c[picks]


def filtered_sfm(model_folder: Path, sfm_to_gt: np.ndarray, track_length: int, reproj_error: float) -> np.ndarray:
    import pycolmap

    points = pycolmap.Reconstruction(str(model_folder)).points3D
    kept = [p.xyz for p in points.values() if p.track.length() > track_length and p.error < reproj_error]
    homogeneous = np.concatenate([np.vstack(kept), np.ones((len(kept), 1))], axis=-1)
    return (sfm_to_gt[:3] @ homogeneous.T).T


def point_crop(src_pts: np.ndarray, tsr_pts: np.ndarray, voxel_size: float, bbx) -> np.ndarray:
    """Their voxel crop: the box's largest side normalized to [-1, 1], res = floor(2 scale /
    voxel) cells, keep the source points whose cell holds a target point."""
    bbx_min, bbx_max = np.array(bbx[0]), np.array(bbx[1])
    dim = np.max(bbx_max - bbx_min)
    scene_origin, scale = bbx_min + (bbx_max - bbx_min) / 2, dim / 2
    res = int(np.floor(2 * scale / voxel_size))

    def quantize(points):
        return np.floor(res * ((points - scene_origin) / scale + 1.0) / 2.0).astype(np.int64)

    occupied = {tuple(cell) for cell in quantize(tsr_pts)}
    return src_pts[np.array([tuple(cell) in occupied for cell in quantize(src_pts)], dtype=bool)]


def compute(dist1: np.ndarray, dist2: np.ndarray, threshold: float) -> dict:
    precision = max(np.mean((dist2 < threshold).astype("float")), 1e-6)
    recall = max(np.mean((dist1 < threshold).astype("float")), 1e-6)
    return {"prec": precision, "recal": recall, "fscore": 2 * precision * recall / (precision + recall)}


def reference_eval(
    pred_mesh: Path, gt_points_file: Path, scene_config: Path, thresholds: Sequence[float], auc_thresholds=(0.01, 1.0, 0.01),
    sfm_path: Optional[Path] = None, track_length: int = 14, reproj_error: float = 2.0, voxel_size: float = 2.0, seed: int = 12345,
) -> dict:
    """P, R, F1 (percent) at `thresholds` and their means over np.arange(*auc_thresholds)."""
    config = read_config(scene_config)
    sfm_to_gt = np.array(config["sfm2gt"], dtype=np.float64)
    verts_trgt = o3d_crop_points(np.asarray(trimesh.load(gt_points_file, process=False).vertices, dtype=np.float64), config["eval_bbx"])
    mesh = trimesh.load(pred_mesh, process=False, force="mesh")
    homogeneous = np.concatenate([np.asarray(mesh.vertices), np.ones((len(mesh.vertices), 1))], axis=-1)
    triangles = open3d_mesh_crop((sfm_to_gt[:3] @ homogeneous.T).T, np.asarray(mesh.faces), config["eval_bbx"])
    verts_pred = sample_points_uniformly(triangles, len(verts_trgt), seed)
    if sfm_path is not None:
        sfm_filtered = filtered_sfm(sfm_path, sfm_to_gt, track_length, reproj_error)
        verts_pred = point_crop(verts_pred, sfm_filtered, voxel_size, config["eval_bbx"])
        verts_trgt = point_crop(verts_trgt, sfm_filtered, voxel_size, config["eval_bbx"])
    dist1, _ = KDTree(verts_pred).query(verts_trgt, k=1, workers=-1)  # gt -> pred: recall
    dist2, _ = KDTree(verts_trgt).query(verts_pred, k=1, workers=-1)  # pred -> gt: precision
    rows = [compute(dist1, dist2, t) for t in thresholds]
    curve = [compute(dist1, dist2, t) for t in np.arange(*auc_thresholds)]
    return {
        "thresholds": list(thresholds),
        "precision": [100 * r["prec"] for r in rows], "recall": [100 * r["recal"] for r in rows],
        "f1": [100 * r["fscore"] for r in rows],
        "auc": {key: 100 * float(np.mean([r[name] for r in curve])) for key, name in
                (("precision", "prec"), ("recall", "recal"), ("f1", "fscore"))},
        "num_gt": int(len(verts_trgt)), "num_pred": int(len(verts_pred)),
    }
