"""The views ns-render renders besides the photos': an orbit, or a camera path file.

Camera path file (JSON), poses in the COLMAP WORLD frame (the frame of the sparse model and of
the meshes ns-extract-mesh writes), OpenCV convention (x right, y down, z forward), pixel
centers at +0.5 as in COLMAP:

    {
      "width": 640, "height": 480,
      "frames": [
        {"camera_to_world": [[r00, r01, r02, tx], [r10, r11, r12, ty], [r20, r21, r22, tz]],
         "fx": 500.0, "fy": 500.0, "cx": 320.0, "cy": 240.0},
        ...
      ]
    }

`camera_to_world` is 3 x 4 or 4 x 4 (last row 0 0 0 1); its rotation must be a proper rotation
(orthonormal, determinant +1). `fx`, `fy` are required; `cx`, `cy` default to the image center.
A COLMAP image's camera_to_world is the inverse of its [R | t] (images.txt: world-to-camera).
Poses are mapped to the run's normalized frame with its dataparser transform
(dataparser_transforms.json: normalized = scale * (R @ world + t)), so a camera at world
position p with rotation Q becomes position scale * (R p + t) and rotation R Q.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, List, Sequence

import numpy as np
import torch
from torch import Tensor

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.utils.errors import CpastUserError

ORTHONORMAL_TOLERANCE = 1e-3
ORBIT_FRAMING_MARGIN = 1.1  # the sphere fills 1 / 1.1 of the image's shorter side


@dataclass
class CameraPath:
    """A parsed camera path file, still in the COLMAP world frame."""

    camera_to_worlds: np.ndarray  # float64 [num_frames, 3, 4], OpenCV convention
    intrinsics: np.ndarray  # float64 [num_frames, 4]: fx, fy, cx, cy
    width: int
    height: int

    def to_normalized_cameras(self, dataparser_transform: np.ndarray, dataparser_scale: float) -> Cameras:
        """Cameras in the run's normalized frame (`dataparser_transform` [3, 4])."""
        rotation, translation = dataparser_transform[:, :3], dataparser_transform[:, 3]
        if not is_rotation(rotation):
            raise CpastUserError("the run's dataparser transform is not a rotation; retrain with this cpast version")
        poses = np.empty_like(self.camera_to_worlds)
        poses[:, :, :3] = rotation @ self.camera_to_worlds[:, :, :3]
        poses[:, :, 3] = dataparser_scale * (self.camera_to_worlds[:, :, 3] @ rotation.T + translation)
        fx, fy, cx, cy = torch.as_tensor(self.intrinsics, dtype=torch.float32).unbind(dim=-1)
        widths, heights = (torch.full((len(poses),), size, dtype=torch.long) for size in (self.width, self.height))
        return pinhole_cameras(torch.as_tensor(poses, dtype=torch.float32), fx, fy, cx, cy, widths, heights)


def pinhole_cameras(camera_to_worlds: Tensor, fx: Tensor, fy: Tensor, cx: Tensor, cy: Tensor, width: Tensor, height: Tensor) -> Cameras:
    """Cameras without distortion from poses [n, 3, 4] and per-camera intrinsics [n]."""
    return Cameras(
        camera_to_worlds=camera_to_worlds, fx=fx, fy=fy, cx=cx, cy=cy, width=width.long(), height=height.long(),
        distortion_params=torch.zeros(len(camera_to_worlds), 4),
    )


def is_rotation(matrix: np.ndarray) -> bool:
    """Orthonormal with determinant +1 (no scale, no mirror), up to ORTHONORMAL_TOLERANCE."""
    matrix = np.asarray(matrix, dtype=np.float64)
    orthonormal = np.allclose(matrix.T @ matrix, np.eye(3), atol=ORTHONORMAL_TOLERANCE)
    return bool(orthonormal and np.linalg.det(matrix) > 0)


def read_camera_path(path: Path) -> CameraPath:
    """Parse and check a camera path file; any problem is a one-line CpastUserError naming it."""
    path = Path(path)
    payload = _read_json(path)
    if not isinstance(payload, dict):
        raise CpastUserError(f"{path}: a camera path must be a JSON object with width, height and frames")
    width, height = _positive_int(payload, "width", path), _positive_int(payload, "height", path)
    frames = payload.get("frames")
    if not isinstance(frames, list) or not frames:
        raise CpastUserError(f"{path}: 'frames' must be a non-empty list of cameras")
    poses, intrinsics = zip(*(_parse_frame(frame, index, path, width, height) for index, frame in enumerate(frames)))
    return CameraPath(np.stack(poses), np.stack(intrinsics), width, height)


def _read_json(path: Path) -> Any:
    if not path.is_file():
        raise CpastUserError(f"{path}: camera path file not found")
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise CpastUserError(f"{path}: not valid JSON ({str(error).splitlines()[0]})") from error


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _positive_int(payload: dict, key: str, path: Path) -> int:
    value = payload.get(key)
    if not isinstance(value, int) or isinstance(value, bool) or value <= 0:
        raise CpastUserError(f"{path}: '{key}' must be a positive integer (pixels), got {value!r}")
    return value


def _parse_frame(frame: Any, index: int, path: Path, width: int, height: int):
    """(camera_to_world [3, 4], intrinsics [4]) of frame `index`."""
    where = f"{path}: frame {index}"
    if not isinstance(frame, dict):
        raise CpastUserError(f"{where}: must be an object with camera_to_world, fx, fy (cx, cy optional)")
    pose = _parse_pose(frame.get("camera_to_world"), where)
    defaults = {"cx": width / 2.0, "cy": height / 2.0}
    values = []
    for key in ("fx", "fy", "cx", "cy"):
        value = frame.get(key, defaults.get(key))
        if not _is_number(value) or (key in ("fx", "fy") and value <= 0):
            raise CpastUserError(f"{where}: '{key}' must be a {'positive ' if key in ('fx', 'fy') else ''}number, got {value!r}")
        values.append(float(value))
    return pose, np.array(values)


def _parse_pose(matrix: Any, where: str) -> np.ndarray:  # -> [3, 4]
    rows_ok = isinstance(matrix, list) and len(matrix) in (3, 4)
    rows_ok = rows_ok and all(isinstance(row, list) and len(row) == 4 and all(map(_is_number, row)) for row in matrix)
    if not rows_ok:
        raise CpastUserError(f"{where}: 'camera_to_world' must be a 3x4 or 4x4 nested list of numbers")
    pose = np.array(matrix, dtype=np.float64)
    if len(pose) == 4 and not np.allclose(pose[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
        raise CpastUserError(f"{where}: the last row of a 4x4 'camera_to_world' must be 0 0 0 1")
    if not is_rotation(pose[:3, :3]):
        raise CpastUserError(f"{where}: the rotation of 'camera_to_world' is not orthonormal with determinant +1")
    return pose[:3]


def scene_up_axis(cameras: Cameras) -> Tensor:  # [3]
    """The cameras' average up direction (-y in the OpenCV convention): +z after the
    dataparser's orientation; +z too if the cameras disagree completely."""
    up = -cameras.camera_to_worlds[:, :, 1].double().mean(dim=0)
    return up / up.norm() if up.norm() > 1e-6 else torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)


def look_at(positions: Tensor, target: Tensor, up: Tensor) -> Tensor:
    """OpenCV camera_to_worlds [n, 3, 4] at `positions` [n, 3] looking at `target` [3], with
    the image's up (-y) towards `up` [3] (positions must not be straight above the target)."""
    forward = torch.nn.functional.normalize(target - positions, dim=-1)  # z
    right = torch.nn.functional.normalize(torch.linalg.cross(forward, up.expand_as(forward)), dim=-1)  # x
    down = torch.linalg.cross(forward, right)  # y
    return torch.cat([torch.stack([right, down, forward], dim=-1), positions[:, :, None]], dim=-1)


def orbit_cameras(template: Cameras, up: Tensor, num_views: int, sphere_radius: float, elevation_deg: float = 20.0) -> Cameras:
    """`num_views` cameras on a circle around the scene sphere (centered at the origin of the
    normalized frame) and its up axis, `elevation_deg` above the horizon, far enough that the
    sphere fits the image, with the intrinsics of `template`'s first camera."""
    up = up.double()
    fx, fy, width, height = (float(value[0]) for value in (template.fx, template.fy, template.width, template.height))
    half_fov = min(math.atan(width / (2 * fx)), math.atan(height / (2 * fy)))
    distance = ORBIT_FRAMING_MARGIN * sphere_radius / math.sin(half_fov)
    # Two horizontal axes perpendicular to `up`.
    helper = torch.tensor([1.0, 0.0, 0.0] if abs(float(up[0])) < 0.9 else [0.0, 1.0, 0.0], dtype=torch.float64)
    east = torch.nn.functional.normalize(torch.linalg.cross(up, helper), dim=0)
    north = torch.linalg.cross(up, east)
    azimuths = torch.arange(num_views, dtype=torch.float64) * (2 * math.pi / num_views)  # [n]
    elevation = math.radians(elevation_deg)
    horizontal = torch.cos(azimuths)[:, None] * east + torch.sin(azimuths)[:, None] * north  # [n, 3]
    positions = distance * (math.cos(elevation) * horizontal + math.sin(elevation) * up)
    poses = look_at(positions, torch.zeros(3, dtype=torch.float64), up).float()

    def repeated(values: Tensor) -> Tensor:
        return values[:1].expand(num_views).clone()

    return pinhole_cameras(
        poses, repeated(template.fx), repeated(template.fy), repeated(template.cx), repeated(template.cy),
        repeated(template.width), repeated(template.height),
    )


def view_names(filenames: Sequence[Path]) -> List[str]:
    """File stems as view names, made unique (img.png and img.jpg -> img, img_2)."""
    names: List[str] = []
    for filename in filenames:
        stem, copy = Path(filename).stem, 1
        name = stem
        while name in names:
            copy += 1
            name = f"{stem}_{copy}"
        names.append(name)
    return names
