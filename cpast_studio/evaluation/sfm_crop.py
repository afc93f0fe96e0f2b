"""The SfM crop of NeuralRecon-W's evaluation: keep what lies in voxels that hold well-tracked
SfM points (their utils/eval_utils.py, filtered_sfm + point_crop).

Points seen by more than `min_track_length` images with a mean reprojection error under
`max_error` pixels are mapped to the gt frame; a grid of cubes of about `voxel_size` (gt
units) covers the evaluation box, anchored as theirs is: a cube of the box's largest side
around its center, cut into floor(side / voxel_size) cells per axis. Only points in cells that
hold such an SfM point are scored (the gt's and the prediction's alike).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from cpast_studio.utils.errors import CpastUserError


@dataclass
class SfmPoints:
    positions: np.ndarray  # [n, 3], SfM frame
    track_lengths: np.ndarray  # [n]: images that see each point
    errors: np.ndarray  # [n]: mean reprojection error, pixels


def read_sfm_points(model_folder: Path) -> SfmPoints:
    """points3D of a COLMAP model (text or binary) with their track lengths and errors."""
    from cpast_studio.utils.pycolmap_import import pycolmap  # lazily: --help stays fast

    model_folder = Path(model_folder)
    if not model_folder.is_dir():
        raise CpastUserError(f"{model_folder}: no such COLMAP model folder (for --sfm-crop)")
    try:
        points = pycolmap.Reconstruction(str(model_folder)).points3D
    except Exception as error:  # noqa: BLE001 - pycolmap raises ValueError/RuntimeError on bad files
        message = (str(error).strip().splitlines() or [type(error).__name__])[-1]
        raise CpastUserError(f"{model_folder}: could not read the COLMAP model ({message})") from error
    ordered = [points[point_id] for point_id in sorted(points.keys())]
    return SfmPoints(
        positions=np.array([p.xyz for p in ordered], dtype=np.float64).reshape(-1, 3),
        track_lengths=np.array([p.track.length() for p in ordered], dtype=np.int64),
        errors=np.array([p.error for p in ordered], dtype=np.float64),
    )


def well_tracked(points: SfmPoints, min_track_length: int, max_error: float) -> np.ndarray:
    """[k, 3] SfM-frame positions of points seen by more than `min_track_length` images with an
    error below `max_error` (NeuralRecon-W's strict inequalities)."""
    keep = (points.track_lengths > min_track_length) & (points.errors < max_error)
    return points.positions[keep]


def voxel_mask(points: np.ndarray, anchors: np.ndarray, voxel_size: float, eval_bbx: np.ndarray) -> np.ndarray:
    """[n] bool: which points [n, 3] (inside eval_bbx [2, 3]) share a grid cell with an anchor [k, 3]."""
    low, high = eval_bbx
    half_side = float(np.max(high - low)) / 2
    cells = max(int(np.floor(2 * half_side / voxel_size)), 1)
    cell_size, origin = 2 * half_side / cells, (low + high) / 2 - half_side

    def cell_of(positions: np.ndarray) -> np.ndarray:  # [m, 3] -> [m, 3] int64
        return np.floor((positions - origin) / cell_size).astype(np.int64)

    anchor_cells = cell_of(anchors)
    anchor_cells = anchor_cells[np.all((anchor_cells >= 0) & (anchor_cells <= cells), axis=1)]  # cells the box can touch

    def key(cell: np.ndarray) -> np.ndarray:  # [m, 3] -> [m], one number per cell
        return (cell[:, 0] * (cells + 1) + cell[:, 1]) * (cells + 1) + cell[:, 2]

    return np.isin(key(np.clip(cell_of(points), 0, cells)), key(anchor_cells))
