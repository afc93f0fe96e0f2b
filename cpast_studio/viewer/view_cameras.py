"""Browser camera <-> our Cameras. viser and cpast share the OpenCV convention (x right, y down,
z forward; viser's wxyz and position are the camera-to-world rotation and center), and the
viewer's world is the dataparser's normalized frame, so a pose passes through unchanged."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Tuple

import numpy as np
import torch
import viser.transforms as tf

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.utils.camera_paths import pinhole_cameras


def rotation_matrix_to_wxyz(rotation: np.ndarray) -> np.ndarray:  # [3, 3] -> [4]
    return tf.SO3.from_matrix(np.asarray(rotation, dtype=np.float64)).wxyz


def wxyz_to_rotation_matrix(wxyz: np.ndarray) -> np.ndarray:  # [4] -> [3, 3]
    return tf.SO3(np.asarray(wxyz, dtype=np.float64)).as_matrix()


@dataclass(frozen=True)
class ViewState:
    """Where a browser looks from: comparable, so an unchanged camera renders nothing new."""

    wxyz: Tuple[float, float, float, float]
    position: Tuple[float, float, float]
    fov: float  # vertical field of view, radians
    aspect: float  # width / height of the browser canvas

    @staticmethod
    def of(camera) -> "ViewState":
        """The state of a viser CameraHandle."""
        return ViewState(
            tuple(float(v) for v in camera.wxyz), tuple(float(v) for v in camera.position), float(camera.fov), float(camera.aspect)
        )

    def camera_to_world(self) -> np.ndarray:  # [3, 4]
        return np.concatenate([wxyz_to_rotation_matrix(np.array(self.wxyz)), np.array(self.position)[:, None]], axis=1)

    def look_at_and_up(self, distance: float) -> Tuple[np.ndarray, np.ndarray]:  # [3], [3]
        """A browser camera's look-at point `distance` ahead of this view and its up direction."""
        pose = self.camera_to_world()
        return pose[:, 3] + distance * pose[:, 2], -pose[:, 1]  # OpenCV: z forward, y down


def image_size(aspect: float, longest_side: int) -> Tuple[int, int]:
    """(width, height) of a picture of the canvas' aspect whose longest side is `longest_side`."""
    if aspect >= 1.0:
        return longest_side, max(1, round(longest_side / aspect))
    return max(1, round(longest_side * aspect)), longest_side


def view_camera(view: ViewState, longest_side: int) -> Cameras:
    """One pinhole camera seeing what the browser sees, `longest_side` pixels wide or high."""
    width, height = image_size(view.aspect, longest_side)
    focal = height / (2.0 * math.tan(view.fov / 2.0))

    def one(value) -> torch.Tensor:
        return torch.tensor([value])

    pose = torch.as_tensor(view.camera_to_world(), dtype=torch.float32)[None]
    return pinhole_cameras(pose, one(focal), one(focal), one(width / 2.0), one(height / 2.0), one(width), one(height))


def photo_view(cameras: Cameras, index: int) -> ViewState:
    """The view of a training camera (its frustum in the scene, and where a click on it goes)."""
    pose = cameras.camera_to_worlds[index].double().numpy()
    width, height = float(cameras.width[index]), float(cameras.height[index])
    fov = 2.0 * math.atan2(height / 2.0, float(cameras.fy[index]))
    return ViewState(tuple(rotation_matrix_to_wxyz(pose[:, :3])), tuple(pose[:, 3]), fov, width / height)


def ray_cosines(cameras: Cameras) -> torch.Tensor:  # -> [h, w]: cos(ray, optical axis) of camera 0
    """Turns distance along a ray into depth along the optical axis (what viser composites with)."""
    width, height = int(cameras.width[0]), int(cameras.height[0])
    ys, xs = torch.meshgrid(torch.arange(height) + 0.5, torch.arange(width) + 0.5, indexing="ij")
    x = (xs - cameras.cx[0]) / cameras.fx[0]
    y = (ys - cameras.cy[0]) / cameras.fy[0]
    return 1.0 / torch.sqrt(1.0 + x**2 + y**2)
