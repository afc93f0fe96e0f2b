"""A Heritage-Recon scene's config.yaml: NeuralRecon-W's per-scene metadata.

    name: brandenburg_gate
    origin: [x, y, z]          # center of the scene sphere, SfM (COLMAP) frame
    radius: r                  # its radius, SfM units
    eval_bbx: [[min x, y, z], [max x, y, z]]   # axis-aligned evaluation box, gt (LiDAR) frame
    voxel_size: v              # NeuralRecon-W's sparse voxels, SfM units
    min_track_length: n        # SfM points seen by at least n images make those voxels
    sfm2gt: 4 x 4              # gt = sfm2gt @ [sfm; 1], a similarity (scale included)

Every key is optional here; the code that needs one asks for it and names the file if it is
missing. Read by the COLMAP dataparser (origin, radius) and by ns-eval-mesh / ns-extract-mesh
(eval_bbx, sfm2gt), so it lives in the engine.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np

from cpast_studio.utils.errors import CpastUserError


@dataclass
class SceneConfig:
    path: Path
    name: Optional[str]
    origin: Optional[np.ndarray]  # [3], SfM frame
    radius: Optional[float]  # SfM units
    eval_bbx: Optional[np.ndarray]  # [2, 3]: min and max corner, gt frame
    voxel_size: Optional[float]  # SfM units
    min_track_length: Optional[int]
    sfm2gt: Optional[np.ndarray]  # [4, 4], float64

    def require(self, key: str, purpose: str):
        value = getattr(self, key)
        if value is None:
            raise CpastUserError(f"{self.path}: no {key} (needed {purpose})")
        return value

    def sfm_to_gt(self, points: np.ndarray) -> np.ndarray:  # [n, 3] SfM frame -> [n, 3] gt frame
        matrix = self.require("sfm2gt", "to map the SfM frame to the ground truth's")
        return np.asarray(points, dtype=np.float64) @ matrix[:3, :3].T + matrix[:3, 3]

    @property
    def sfm_to_gt_scale(self) -> float:
        """gt units per SfM unit (the cube root of the determinant of the linear part)."""
        matrix = self.require("sfm2gt", "to map the SfM frame to the ground truth's")
        return float(abs(np.linalg.det(matrix[:3, :3])) ** (1.0 / 3.0))


def read_scene_config(path: Path) -> SceneConfig:
    """Parse and check config.yaml; a CpastUserError names the file and the bad key."""
    import yaml

    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as error:
        raise CpastUserError(f"{path}: cannot read ({error.strerror or type(error).__name__})") from error
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise CpastUserError(f"{path}: not valid YAML{where} ({getattr(error, 'problem', None) or error})") from error
    if not isinstance(data, dict):
        raise CpastUserError(f"{path}: expected a mapping of keys (origin, radius, eval_bbx, sfm2gt, ...)")
    return SceneConfig(
        path=path,
        name=None if data.get("name") is None else str(data["name"]),
        origin=_array(data, "origin", (3,), path),
        radius=_positive(data, "radius", path),
        eval_bbx=_eval_bbx(data, path),
        voxel_size=_positive(data, "voxel_size", path),
        min_track_length=_count(data, "min_track_length", path),
        sfm2gt=_sfm2gt(data, path),
    )


def _array(data: dict, key: str, shape: tuple, path: Path) -> Optional[np.ndarray]:
    if data.get(key) is None:
        return None
    try:
        value = np.asarray(data[key], dtype=np.float64)
    except (TypeError, ValueError) as error:
        raise CpastUserError(f"{path}: {key} must hold numbers ({error})") from error
    if value.shape != shape or not np.all(np.isfinite(value)):
        raise CpastUserError(f"{path}: {key} must be {' x '.join(map(str, shape))} finite numbers, got {data[key]!r}")
    return value


def _positive(data: dict, key: str, path: Path) -> Optional[float]:
    if data.get(key) is None:
        return None
    value = data[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not np.isfinite(value) or value <= 0:
        raise CpastUserError(f"{path}: {key} must be a positive number, got {value!r}")
    return float(value)


def _count(data: dict, key: str, path: Path) -> Optional[int]:
    value = data.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise CpastUserError(f"{path}: {key} must be a whole number >= 0, got {value!r}")
    return value


def _eval_bbx(data: dict, path: Path) -> Optional[np.ndarray]:
    corners = data.get("eval_bbx")
    if corners is None:
        return None
    if not isinstance(corners, (list, tuple)) or len(corners) != 2 or not all(isinstance(c, (list, tuple)) and len(c) >= 3 for c in corners):
        raise CpastUserError(f"{path}: eval_bbx must be [[min x, y, z], [max x, y, z]], got {corners!r}")
    box = _array({"eval_bbx": [list(c)[:3] for c in corners]}, "eval_bbx", (2, 3), path)  # NeuralRecon-W reads [:3]
    if not np.all(box[0] < box[1]):
        raise CpastUserError(f"{path}: eval_bbx's first corner must be below its second on every axis, got {corners!r}")
    return box


def _sfm2gt(data: dict, path: Path) -> Optional[np.ndarray]:
    rows = data.get("sfm2gt")
    if rows is None:
        return None
    shape = (len(rows), 4) if isinstance(rows, (list, tuple)) and len(rows) in (3, 4) else (4, 4)
    matrix = np.eye(4)
    matrix[: shape[0]] = _array(data, "sfm2gt", shape, path)
    if not np.allclose(matrix[3], [0, 0, 0, 1]) or abs(np.linalg.det(matrix[:3, :3])) < 1e-12:
        raise CpastUserError(f"{path}: sfm2gt must be an invertible 4 x 4 transform with last row [0, 0, 0, 1]")
    return matrix
