"""Geometry and color scores of a predicted mesh against a ground-truth mesh (ns-eval-mesh).

The procedure follows NeuralRecon-W's evaluation (Sun et al. 2022, utils/eval_mesh.py):

1. Crop. The region evaluated is a box enlarged by `crop_margin * width` on every side: the
   scene's evaluation box when one is given (NeuralRecon-W's per-scene bounding box: the
   building from the ground to its top; a synthetic scene.json has one), else the ground truth's
   oriented bounding box (it hugs the building whatever the rotation of the world frame). Each
   mesh keeps its faces whose centroid lies inside, and faces longer than CROP_EDGE x width that
   the boundary cuts are clipped to it exactly (a ground plane of a few large triangles). So
   floaters, far ground and the underside of a reconstructed ground slab do not lower precision,
   and ground far from the building does not lower recall.
2. Sampling. `num_samples` points are drawn uniformly on each surface: faces are picked with
   probability proportional to their area, then uniform barycentric coordinates inside the face,
   with the same fixed seed for both meshes. A sample's color is the vertex colors interpolated with
   its barycentric weights (the face color for face-colored meshes).
3. Distances: d_pred[i] from (cropped) predicted sample i to the whole gt *surface*, d_gt[j]
   from (cropped) gt sample j to the whole predicted surface (no false misses at the boundary):
   exact point-to-triangle distances (SurfaceIndex) up to a cap (the largest threshold or t_max),
   beyond which a distance only counts as "farther".
   NeuralRecon-W measures to the other side's points (their gt is a dense scan); samples against
   samples would add the sample spacing to every distance (2.6 world units at 100k samples on the
   theater scene, over its low threshold of 0.86) and make the scores depend on `num_samples`.
4. Scores at a threshold t, in percent: precision P(t) = fraction of d_pred <= t,
   recall R(t) = fraction of d_gt <= t, F1 = 2PR / (P + R) (0 where P + R = 0).
5. AUC (NeuralRecon-W's "All" column; their code does not say how it is computed, so here is
   the definition): the normalized area under each curve on [0, t_max],
   AUC = (1 / t_max) * integral_0^t_max P(t) dt, by the midpoint rule: the mean of P over the
   `steps` evenly spaced thresholds (i - 1/2) * t_max / steps, i = 1..steps; likewise for R, and
   for F1 computed from P and R at each of them. In percent; t_max = the largest threshold unless
   given. A perfect mesh scores 100. (The trapezoid rule would need P(0), which is floating-point
   noise: 0 to 40% of exactly-zero distances for identical meshes.)
6. Width. Relative thresholds are fractions of the building width: `width` if given, else the
   scene.json's "building_width", else the largest extent of the gt's oriented bounding box (a gt
   that includes ground, like the synthetic scenes' plaza, is much wider than its building).
7. Color, when both meshes have colors. Chromaticity c = rgb / (r + g + b), rgb in [0, 1]; where
   r + g + b < DARK_SUM (nearly black: the hue is noise) c is gray (1/3, 1/3, 1/3). Each gt sample
   within the largest threshold of the predicted surface is compared with the predicted color
   at its closest point there (barycentric interpolation); the others are ignored. Error = mean L1
   distance |c_gt - c_pred|_1 (0: same hue and saturation whatever the exposure; pure red against
   gray: 4/3), over all compared gt samples and over the "colored" ones (gt chromaticity farther
   than `colored_threshold`, L1, from gray: a red dome, not beige stone), each next to the gray
   reference (the prediction with every color replaced by its luminance, so chromaticity 1/3) and
   ratio = error / gray reference: 0 perfect, about 1 no better than a gray mesh, > 1 worse.
   Given the workspace the mesh was trained on, also over the gt samples a color photo sees
   ("seen_by_color": inside it, not hidden by the gt surface; photo_visibility.py) and the rest
   ("gray_only"): measured color against the field's extrapolation.
8. Alignment (optional, `refine_alignment`). Before all of the above the prediction can be moved onto
   the gt by a similarity ICP of its samples inside the region (icp_alignment.py), as Tanks and
   Temples refines its alignment: for a mesh in a frame only roughly aligned to the gt's.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Optional, Sequence

import numpy as np
import trimesh
from scipy.spatial import cKDTree

from cpast_studio.evaluation.crop_region import CropBox, crop_mesh
from cpast_studio.evaluation.icp_alignment import STAGES as ICP_STAGES
from cpast_studio.evaluation.icp_alignment import refine_alignment as refine_alignment_icp
from cpast_studio.utils.colors import COLORED_THRESHOLD
from cpast_studio.utils.errors import CpastUserError

DARK_SUM = 0.05
"""r + g + b (each in [0, 1]) below which a color counts as gray: its chromaticity is noise."""
GRAY_CHROMATICITY = np.full(3, 1.0 / 3.0)
QUERY_CHUNK = 8192
"""Points per batch of closest-point queries (bounds memory)."""
CROP_EDGE = 0.005
"""Faces longer than this (a fraction of the width) that the crop box's boundary cuts are clipped exactly."""
NEIGHBOURS = 8
"""Nearest face centroids tried first per size class."""
MAX_SIZE_CLASSES = 12
"""Faces smaller than 1/2^11 of the largest share the last size class."""
ALIGNMENT_SAMPLES = 20_000
"""Prediction samples --refine-alignment fits the similarity to: 7 unknowns, and a few seconds per ICP step."""


@dataclass
class SurfaceSamples:
    points: np.ndarray  # [n, 3]
    colors: Optional[np.ndarray]  # [n, 3] rgb in [0, 1]; None for a mesh without colors


class SurfaceIndex:
    """Exact closest points on a mesh for query points within a cap of it.

    Faces are grouped into size classes (radius: centroid to farthest corner; within a factor 2 in a
    class), each with a KD-tree over its centroids. A face of radius r whose centroid lies at D from
    a point is at least max(D - r, distance to its plane) away. Per class, the k nearest centroids
    give candidates, and where the k-th is not far enough to rule out the rest, a ball query of
    radius min(best so far, cap) + (the class's largest r) returns every face that could still be
    closer. Small faces go first: they give tight bounds before the large faces' looser ones."""

    def __init__(self, mesh: trimesh.Trimesh):
        self.triangles = np.asarray(mesh.triangles, dtype=np.float64)  # [f, 3, 3]
        self.centroids = self.triangles.mean(axis=1)  # [f, 3]
        self.radii = np.linalg.norm(self.triangles - self.centroids[:, None], axis=2).max(axis=1)  # [f]
        corners = self.triangles
        normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # [f, 3]
        lengths = np.linalg.norm(normals, axis=1, keepdims=True)
        self.normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)  # 0: degenerate
        ratios = self.radii.max() / np.maximum(self.radii, 1e-12 * self.radii.max())
        size_classes = np.minimum(np.log2(ratios), MAX_SIZE_CLASSES - 1).astype(int)  # [f]
        self.classes = []  # (face ids [c], KD-tree over their centroids, largest radius), smallest first
        for size_class in sorted(set(size_classes), reverse=True):
            faces = np.flatnonzero(size_classes == size_class)
            self.classes.append((faces, cKDTree(self.centroids[faces]), float(self.radii[faces].max())))

    def closest_points(self, points: np.ndarray, cap: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """For points [n, 3]: distance to the surface [n] (inf beyond `cap`), face [n], closest point [n, 3]."""
        best = (np.full(len(points), np.inf), np.zeros(len(points), int), np.zeros_like(points))
        for start in range(0, len(points), QUERY_CHUNK):
            chunk = np.arange(start, min(start + QUERY_CHUNK, len(points)))
            for faces, tree, radius in self.classes:
                self._search_class(points, chunk, faces, tree, radius, cap, best)
        distances, faces, closest = best
        distances[distances > cap] = np.inf
        return distances, faces, closest

    def _search_class(self, points, chunk, faces, tree, radius, cap, best) -> None:
        k = min(NEIGHBOURS, len(faces))
        # centroids farther than cap + radius hold no face within the cap: inf (and index len(faces))
        found = tree.query(points[chunk], k, distance_upper_bound=cap + radius, workers=-1)
        centroid_distances, nearest = (a.reshape(len(chunk), k) for a in found)  # [c, k]
        for columns in (slice(0, 1), slice(1, k)):  # the nearest first: its bound prunes the others
            rows, cols = np.nonzero(np.isfinite(centroid_distances[:, columns]))
            self._try_faces(points, chunk[rows], faces[nearest[:, columns][rows, cols]], cap, best)
        if k == len(faces):
            return
        bound = np.minimum(best[0][chunk], cap)
        unsure = centroid_distances[:, -1] - radius < bound  # [c]: a face beyond the k nearest may be closer
        if unsure.any():
            nearby = tree.query_ball_point(points[chunk[unsure]], bound[unsure] + radius, workers=-1)
            counts = np.fromiter(map(len, nearby), int, len(nearby))
            nearby_faces = np.concatenate([np.asarray(n, dtype=int) for n in nearby])
            self._try_faces(points, chunk[unsure].repeat(counts), faces[nearby_faces], cap, best)

    def _try_faces(self, points, query_ids, face_ids, cap, best) -> None:
        """Exact point-to-triangle distance for the (query, face) pairs [p] whose lower bound is under
        the query's best so far (at most cap); keeps each query's closest."""
        distances, faces, closest = best
        offsets = points[query_ids] - self.centroids[face_ids]  # [p, 3]
        lower = np.maximum(np.linalg.norm(offsets, axis=1) - self.radii[face_ids],
                           np.abs(np.einsum("pd,pd->p", offsets, self.normals[face_ids])))  # [p]
        hopeful = lower < np.minimum(distances[query_ids], cap)
        query_ids, face_ids = query_ids[hopeful], face_ids[hopeful]
        if len(query_ids) == 0:
            return
        pair_closest = trimesh.triangles.closest_point(self.triangles[face_ids], points[query_ids])  # [p, 3]
        pair_distances = np.linalg.norm(pair_closest - points[query_ids], axis=1)  # [p]
        order = np.lexsort((pair_distances, query_ids))
        ids, first = np.unique(query_ids[order], return_index=True)
        winners = order[first]
        better = pair_distances[winners] < distances[ids]
        ids, winners = ids[better], winners[better]
        distances[ids], faces[ids] = pair_distances[winners], face_ids[winners]
        closest[ids] = pair_closest[winners]


def load_mesh(path: Path) -> trimesh.Trimesh:
    """Read a triangle mesh; a missing, unreadable, faceless or zero-area file is a CpastUserError."""
    path = Path(path)
    if not path.is_file():
        raise CpastUserError(f"{path}: no such file")
    try:
        mesh = trimesh.load(path, process=False, force="mesh")
    except Exception as error:  # trimesh raises anything from ValueError to KeyError on bad files
        reason = (str(error).splitlines() or [""])[0]
        raise CpastUserError(f"{path}: cannot read a mesh ({type(error).__name__}: {reason})") from error
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise CpastUserError(f"{path}: the mesh has no faces (empty, or a point cloud)")
    if not mesh.area > 0:
        raise CpastUserError(f"{path}: the mesh has zero surface area")
    return mesh


def colors_at(mesh: trimesh.Trimesh, faces: np.ndarray, weights: np.ndarray) -> Optional[np.ndarray]:
    """rgb in [0, 1] [n, 3] at barycentric `weights` [n, 3] in `faces` [n]; None without colors."""
    if mesh.visual.kind == "vertex":
        vertex_colors = np.asarray(mesh.visual.vertex_colors[:, :3], dtype=np.float64) / 255  # [v, 3]
        return np.einsum("nk,nkd->nd", weights, vertex_colors[mesh.faces[faces]])
    if mesh.visual.kind == "face":
        return np.asarray(mesh.visual.face_colors[faces, :3], dtype=np.float64) / 255
    return None


def sample_surface(mesh: trimesh.Trimesh, count: int, seed: int = 0) -> SurfaceSamples:
    """`count` points uniform over the area with their colors (see step 2)."""
    rng = np.random.default_rng(seed)
    areas = mesh.area_faces  # [f]
    faces = rng.choice(len(areas), size=count, p=areas / areas.sum())  # [n]
    u, v = rng.random((2, count))  # [n] each; folded into the triangle below
    outside = u + v > 1
    u[outside], v[outside] = 1 - u[outside], 1 - v[outside]
    weights = np.stack([1 - u - v, u, v], axis=1)  # [n, 3]
    points = np.einsum("nk,nkd->nd", weights, mesh.vertices[mesh.faces[faces]])  # [n, 3]
    return SurfaceSamples(points, colors_at(mesh, faces, weights))


def barycentric(triangles: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Weights [n, 3] of points [n, 3] on triangles [n, 3, 3]; the centroid's for degenerate ones."""
    weights = trimesh.triangles.points_to_barycentric(triangles, points) if len(points) else np.zeros((0, 3))
    weights = np.clip(np.nan_to_num(weights, nan=1 / 3, posinf=1 / 3, neginf=1 / 3), 0, 1)
    return weights / np.maximum(weights.sum(axis=1, keepdims=True), 1e-12)


def read_scene_width(scene_json: Path) -> float:
    """building_width from a synthetic scene's scene.json."""
    try:
        width = json.loads(Path(scene_json).read_text())["building_width"]
    except (OSError, ValueError, KeyError, TypeError) as error:
        raise CpastUserError(f"{scene_json}: no readable building_width ({type(error).__name__})") from error
    return float(width)


def fraction_within(distances: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Percent of `distances` [n] that are <= each threshold [k] -> [k]."""
    ordered = np.sort(distances)
    return 100.0 * np.searchsorted(ordered, thresholds, side="right") / len(ordered)


def precision_recall_f1(
    pred_distances: np.ndarray, gt_distances: np.ndarray, thresholds: Sequence[float]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """P, R and F1 in percent [k] at each threshold [k] (step 4); distances [n] and [m]."""
    thresholds = np.asarray(thresholds, dtype=np.float64)
    precision = fraction_within(pred_distances, thresholds)
    recall = fraction_within(gt_distances, thresholds)
    total = precision + recall
    f1 = np.divide(2 * precision * recall, total, out=np.zeros_like(total), where=total > 0)
    return precision, recall, f1


def threshold_auc(
    pred_distances: np.ndarray, gt_distances: np.ndarray, t_max: float, steps: int = 100
) -> dict[str, float]:
    """Normalized areas under the P, R and F1 curves on [0, t_max], in percent (step 5).

    The midpoint rule: the mean of each curve at the `steps` thresholds (i - 1/2) * t_max / steps,
    i = 1..steps, i.e. (1 / t_max) * integral_0^t_max curve(t) dt; a curve at 100 gives 100.
    """
    thresholds = (np.arange(steps) + 0.5) * (t_max / steps)  # [steps]
    curves = precision_recall_f1(pred_distances, gt_distances, thresholds)
    return {name: float(curve.mean()) for name, curve in zip(("precision", "recall", "f1"), curves)}


def chromaticity(colors: np.ndarray) -> np.ndarray:
    """rgb [n, 3] in [0, 1] -> rgb / (r + g + b) [n, 3]; gray where r + g + b < DARK_SUM."""
    total = colors.sum(axis=1, keepdims=True)  # [n, 1]
    safe_total = np.where(total < DARK_SUM, 1.0, total)
    return np.where(total < DARK_SUM, GRAY_CHROMATICITY, colors / safe_total)


def as_gray(colors: np.ndarray) -> np.ndarray:
    """Each rgb [n, 3] replaced by its luminance (Rec. 601) in all three channels."""
    luminance = colors @ np.array([0.299, 0.587, 0.114])  # [n]
    return np.repeat(luminance[:, None], 3, axis=1)


def _error_summary(gt_chroma: np.ndarray, pred_chroma: np.ndarray, gray_chroma: np.ndarray) -> dict:
    """Mean L1 chromaticity error of the prediction and of the gray reference over [n, 3] pairs."""
    if len(gt_chroma) == 0:
        return {"error": None, "gray_reference": None, "ratio": None, "num_points": 0}
    error = float(np.abs(gt_chroma - pred_chroma).sum(axis=1).mean())
    gray_error = float(np.abs(gt_chroma - gray_chroma).sum(axis=1).mean())
    ratio = error / gray_error if gray_error > 0 else None
    return {"error": error, "gray_reference": gray_error, "ratio": ratio, "num_points": int(len(gt_chroma))}


def color_scores(
    gt_colors: Optional[np.ndarray], pred_colors: Optional[np.ndarray], matched: np.ndarray,
    max_distance: float, colored_threshold: float = COLORED_THRESHOLD, seen_by_color: Optional[np.ndarray] = None,
) -> dict:
    """Chromaticity errors (step 7): gt sample colors [m, 3], predicted colors at their closest
    points [k, 3] for the `matched` gt samples [m] bool (within max_distance); with
    `seen_by_color` [k] bool (a color photo sees the matched sample), also split by it."""
    if gt_colors is None or pred_colors is None:
        missing = "ground truth" if gt_colors is None else "prediction"
        return {"available": False, "reason": f"the {missing} has no vertex or face colors"}
    gt_chroma = chromaticity(gt_colors[matched])  # [k, 3]
    pred_chroma, gray_chroma = chromaticity(pred_colors), chromaticity(as_gray(pred_colors))
    colored = np.abs(gt_chroma - GRAY_CHROMATICITY).sum(axis=1) > colored_threshold  # [k]
    rows = {"all": np.ones(len(gt_chroma), dtype=bool), "colored": colored}
    if seen_by_color is not None:
        rows.update(seen_by_color=seen_by_color, gray_only=~seen_by_color)
    return {
        "available": True, "metric": "mean L1 chromaticity distance", "max_match_distance": max_distance,
        "matched_fraction": float(matched.mean()), "colored_threshold": colored_threshold,
        **{name: _error_summary(gt_chroma[keep], pred_chroma[keep], gray_chroma[keep]) for name, keep in rows.items()},
    }


def resolve_thresholds(
    thresholds: Optional[Sequence[float]], relative_thresholds: Sequence[float], width: float
) -> np.ndarray:
    """World-unit thresholds [k]: `thresholds` if given, else `relative_thresholds` x width."""
    chosen = thresholds if thresholds is not None else np.asarray(relative_thresholds, dtype=np.float64) * width
    return np.asarray(chosen, dtype=np.float64)


def evaluate_meshes(
    pred: trimesh.Trimesh, gt: trimesh.Trimesh, thresholds: Optional[Sequence[float]] = None,
    relative_thresholds: Sequence[float] = (0.005, 0.01, 0.02), width: Optional[float] = None,
    width_source: str = "--width", num_samples: int = 100_000, crop_margin: Optional[float] = 0.05,
    eval_box: Optional[dict] = None, eval_box_source: str = "evaluation box",
    auc_max: Optional[float] = None, auc_steps: int = 100, colored_threshold: float = COLORED_THRESHOLD, seed: int = 0,
    seen_by_color: Optional[Callable[[np.ndarray, float], np.ndarray]] = None, refine_alignment: bool = False,
) -> dict:
    """All scores as a JSON-ready dict. `thresholds` in world units override `relative_thresholds`
    (fractions of the width); `crop_margin` is a fraction of the width, None to not crop;
    `eval_box` (crop_region's JSON form) replaces the gt's oriented bounding box as the region;
    `width_source` and `eval_box_source` say where they came from. `seen_by_color(points [k, 3],
    tolerance)` -> [k] bool, whether a color photo sees each gt sample, splits the color scores.
    `refine_alignment` first moves the prediction onto the gt by a similarity ICP (icp_alignment.py)."""
    oriented = trimesh.bounds.oriented_bounds(gt) if width is None or eval_box is None else None  # ([4, 4], [3])
    if width is None:
        width, width_source = float(oriented[1].max()), "largest extent of the gt oriented bounding box"
    threshold_values = resolve_thresholds(thresholds, relative_thresholds, width)  # [k]
    largest = float(threshold_values.max())
    auc_max = largest if auc_max is None else float(auc_max)
    cap = max(largest, auc_max)

    crop = None
    if crop_margin is not None:
        margin = crop_margin * width
        crop = CropBox.around(*oriented, margin) if eval_box is None else CropBox.from_json(eval_box, margin, f"{eval_box_source} + margin")
    gt_index = SurfaceIndex(gt)
    alignment = None
    if refine_alignment:
        pred, alignment = aligned_to(pred, gt_index, crop, width, seed)
    pred_kept = pred if crop is None else crop_mesh(pred, crop, CROP_EDGE * width, "predicted")
    gt_kept = gt if crop is None else crop_mesh(gt, crop, CROP_EDGE * width, "ground-truth")
    gt_samples = sample_surface(gt_kept, num_samples, seed)
    pred_samples = sample_surface(pred_kept, num_samples, seed)
    pred_distances, _, _ = gt_index.closest_points(pred_samples.points, cap)  # [n]
    gt_distances, pred_faces, pred_points = SurfaceIndex(pred).closest_points(gt_samples.points, cap)  # [m]

    precision, recall, f1 = precision_recall_f1(pred_distances, gt_distances, threshold_values)
    matched = gt_distances <= largest  # [m]
    matched_faces = pred_faces[matched]
    weights = barycentric(pred.triangles[matched_faces], pred_points[matched])  # [k, 3]
    pred_colors = colors_at(pred, matched_faces, weights)
    seen = None if seen_by_color is None else seen_by_color(gt_samples.points[matched], largest)  # [k]
    auc = threshold_auc(pred_distances, gt_distances, auc_max, auc_steps)
    kept = {"pred_area_kept": float(pred_kept.area / pred.area), "gt_area_kept": float(gt_kept.area / gt.area)}
    return {
        "thresholds": threshold_values.tolist(),
        "relative_thresholds": None if thresholds is not None else [float(t) for t in relative_thresholds],
        "width": {"value": float(width), "source": width_source},
        "precision": precision.tolist(), "recall": recall.tolist(), "f1": f1.tolist(),
        "auc": {**auc, "t_max": auc_max, "steps": auc_steps},
        "num_samples": num_samples,
        "crop": None if crop is None else {**crop.to_json(), **kept},
        "color": color_scores(gt_samples.colors, pred_colors, matched, largest, colored_threshold, seen),
        "alignment": alignment,
    }


def aligned_to(pred: trimesh.Trimesh, gt_index: SurfaceIndex, crop: Optional[CropBox], width: float,
               seed: int) -> tuple[trimesh.Trimesh, dict]:
    """(the prediction moved onto the gt surface by a similarity ICP of its samples inside the
    crop, the similarity and its fit as JSON)."""
    kept = pred if crop is None else crop_mesh(pred, crop, CROP_EDGE * width, "predicted")
    sources = sample_surface(kept, ALIGNMENT_SAMPLES, seed).points
    try:
        similarity, fit = refine_alignment_icp(sources, gt_index.closest_points, width)
    except ValueError as error:
        raise CpastUserError(f"--refine-alignment: the prediction is not roughly aligned with the ground truth ({error})") from error
    moved = pred.copy()
    moved.apply_transform(similarity.matrix())
    return moved, {"method": "similarity ICP, prediction samples to their closest gt surface points",
                   "distances": list(ICP_STAGES), "last_distance": ICP_STAGES[-1], "scale": similarity.scale,
                   "rotation_deg": similarity.rotation_degrees(), "matrix": similarity.matrix().tolist(), **fit}
