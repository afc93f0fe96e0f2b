"""Archival-photo-like viewpoints and their COLMAP cameras.

Each view has its own pycolmap camera (model, size and distortion vary, or
with one_camera the same intrinsics for all), a pose in the building's local
frame, and gives pixel rays through the camera's own (distorting) model:
pixel -> camera.cam_from_img -> ray, so the rendered images agree exactly
with the COLMAP cameras written later.

COLMAP's image coordinates put the centre of the top-left pixel at (0.5, 0.5).
"""

from dataclasses import dataclass

import cv2  # noqa: F401  (import before pycolmap: with pycolmap 4.2.1 first, PNG writes crash)
import numpy as np
import pycolmap

CAMERA_MODELS = ("PINHOLE", "SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV")
ASPECT_RATIOS = (4 / 3, 3 / 2, 1.0, 5 / 4, 3 / 4, 4 / 5)
ONE_CAMERA_MODEL = "OPENCV"  # a real lens: its own principal point, fx != fy, distortion
ONE_CAMERA_FOV_DEG = 54.0  # a 35 mm lens on a full-frame camera, across the long side


@dataclass
class View:
    image_id: int
    camera: pycolmap.Camera
    rotation: np.ndarray  # [3, 3] cam_from_local rotation (rows: right, down, forward)
    center: np.ndarray  # [3] camera centre in the local frame
    kind: str  # "full" (whole building) or "detail" (close-up of the lower facade)
    elevated: bool
    max_normalized_radius: float = 0.0  # largest undistorted |x/z| inside the image

    @property
    def width(self):
        return self.camera.width

    @property
    def height(self):
        return self.camera.height

    def pixel_rays(self, supersample=1):
        """Rays through a supersample x supersample grid in every pixel.

        Returns origins [H * W * s * s, 3], unit directions [same, 3] in the
        local frame, ordered by (row, col, sub-row, sub-col).
        """
        offsets = (np.arange(supersample) + 0.5) / supersample
        cols = (np.arange(self.width)[:, None] + offsets[None, :]).reshape(-1)  # [W * s]
        rows = (np.arange(self.height)[:, None] + offsets[None, :]).reshape(-1)  # [H * s]
        grid_x, grid_y = np.meshgrid(cols, rows)  # [H * s, W * s]
        pixels = np.stack([grid_x, grid_y], axis=-1)
        pixels = pixels.reshape(self.height, supersample, self.width, supersample, 2).transpose(0, 2, 1, 3, 4)
        return self.rays_through(pixels.reshape(-1, 2))

    def rays_through(self, pixels):
        """Local-frame rays through image points [num, 2] (distortion removed)."""
        normalized = self.camera.cam_from_img(np.ascontiguousarray(pixels, dtype=np.float64))  # [num, 2]
        dirs_cam = np.concatenate([normalized, np.ones((len(pixels), 1))], axis=1)
        dirs = dirs_cam @ self.rotation  # rotation.T applied to each row
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
        return np.broadcast_to(self.center, dirs.shape).copy(), dirs

    def project(self, points, margin=0.0):
        """Image points [num, 2] of local points [num, 3] and whether they fall inside the image."""
        cam = (points - self.center) @ self.rotation.T  # [num, 3]
        in_front = cam[:, 2] > 1e-3
        safe_cam = np.where(in_front[:, None], cam, [0.0, 0.0, 1.0])
        normalized = safe_cam[:, :2] / safe_cam[:, 2:]
        pixels = self.camera.img_from_cam(np.ascontiguousarray(safe_cam), check_cheirality=False)
        # far outside the field of view polynomial distortion folds back; reject those points
        within_fov = np.linalg.norm(normalized, axis=1) <= self.max_normalized_radius * 1.02
        inside = (
            in_front
            & within_fov
            & (pixels[:, 0] >= margin)
            & (pixels[:, 0] <= self.width - margin)
            & (pixels[:, 1] >= margin)
            & (pixels[:, 1] <= self.height - margin)
        )
        return pixels, inside


def look_at_rotation(center, target, roll):
    """cam_from_local rotation [3, 3] of a camera at center looking at target, z up."""
    forward = target - center
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    c, s = np.cos(roll), np.sin(roll)
    roll_about_forward = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    return roll_about_forward @ rotation


def sample_image_size(rng, long_side=(160, 320)):
    """(width, height): longest side in long_side (px, inclusive), varied aspect ratio."""
    longest = int(rng.integers(long_side[0], long_side[1] + 1))
    aspect = ASPECT_RATIOS[rng.integers(len(ASPECT_RATIOS))]  # width / height
    if aspect >= 1:
        return longest, max(96, int(round(longest / aspect)))
    return max(96, int(round(longest * aspect))), longest


def make_camera(camera_id, model, width, height, focal, rng):
    """pycolmap camera with a slightly off-centre principal point and small real distortion."""
    camera = pycolmap.Camera.create_from_model_name(camera_id, model, focal, width, height)
    cx = width / 2 + rng.uniform(-0.03, 0.03) * width
    cy = height / 2 + rng.uniform(-0.03, 0.03) * height
    fy = focal * (1 + rng.uniform(-0.01, 0.01))
    params = {
        "SIMPLE_PINHOLE": [focal, cx, cy],
        "PINHOLE": [focal, fy, cx, cy],
        "SIMPLE_RADIAL": [focal, cx, cy, rng.uniform(-0.08, 0.05)],
        "RADIAL": [focal, cx, cy, rng.uniform(-0.08, 0.05), rng.uniform(-0.02, 0.02)],
        "OPENCV": [focal, fy, cx, cy, rng.uniform(-0.08, 0.05), rng.uniform(-0.02, 0.02),
                   rng.uniform(-0.002, 0.002), rng.uniform(-0.002, 0.002)],
    }[model]
    camera.params = np.array(params, dtype=np.float64)
    while not _distortion_is_invertible(camera):  # wide views: keep the distortion monotonic over the image
        distortion = np.zeros(len(params), dtype=bool)
        distortion[list(camera.extra_params_idxs())] = True
        camera.params = np.where(distortion, 0.5 * camera.params, camera.params)
    return camera


def _distortion_is_invertible(camera):
    """Undistorting the image border, and a little beyond, round-trips through the model."""
    radius = max_normalized_radius(camera)
    if not np.isfinite(radius):
        return False
    angles = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    beyond = 1.1 * radius * np.stack([np.cos(angles), np.sin(angles)], axis=1)  # [64, 2] normalized
    pixels = camera.img_from_cam(np.c_[beyond, np.ones(len(beyond))])
    return bool(np.allclose(camera.cam_from_img(pixels), beyond, atol=1e-6))


def max_normalized_radius(camera):
    """Largest undistorted radius |(x/z, y/z)| over the image border."""
    w, h = camera.width, camera.height
    t = np.linspace(0, 1, 33)
    zeros, ones = 0 * t, 1 + 0 * t
    edges = [np.c_[t, zeros], np.c_[t, ones], np.c_[zeros, t], np.c_[ones, t]]
    border = np.concatenate(edges) * [w, h]  # [4 * 33, 2] pixels along the four image edges
    normalized = camera.cam_from_img(border)  # [num_border, 2]; NaN where the model cannot be inverted
    return float(np.linalg.norm(normalized, axis=1).max()) if np.isfinite(normalized).all() else np.inf


def _sample_pose(rng, building, kind, elevated, azimuth_span):
    """Camera centre and look-at target in the local frame; azimuths within azimuth_span degrees
    (close-ups within 120) around the front."""
    if kind == "detail":
        lo, hi = building.detail_box
        target = rng.uniform(lo, hi)
        half_span = min(60, azimuth_span / 2)
        azimuth = np.deg2rad(rng.uniform(-half_span, half_span))
        distance = rng.uniform(16, 30)
    else:
        target = building.look_at + rng.normal(0, 1.5, 3)
        azimuth = np.deg2rad(rng.uniform(-azimuth_span / 2, azimuth_span / 2))
        distance = building.bounding_radius * rng.uniform(1.6, 2.8)
    height = rng.uniform(9, 26) if elevated else rng.uniform(1.4, 2.6)
    away = np.array([np.sin(azimuth), -np.cos(azimuth)])  # azimuth 0: straight in front (-y)
    center_xy = target[:2] + distance * away
    return np.array([center_xy[0], center_xy[1], height]), target


def _inside_building(point, building, margin=2.0):
    lo, hi = building.horizontal_bbox()
    return bool(np.all(point[:2] > lo - margin) and np.all(point[:2] < hi + margin))


def sample_views(rng, building, num_views, long_side=(160, 320), azimuth_span=230.0, one_camera=False):
    """num_views views with shuffled camera models (each model used when num_views >= 5), their
    longest sides in long_side (px), from within azimuth_span degrees around the front; with
    one_camera, all taken with the same camera (ONE_CAMERA_MODEL, one size and focal length)."""
    models = [CAMERA_MODELS[i % len(CAMERA_MODELS)] for i in range(num_views)]
    rng.shuffle(models)
    shared = _one_camera(rng, long_side) if one_camera else None
    views = []
    for index in range(num_views):
        kind = "detail" if rng.random() < 0.25 else "full"
        elevated = kind == "full" and rng.random() < 0.35
        center, target = _sample_pose(rng, building, kind, elevated, azimuth_span)
        while _inside_building(center, building):
            center, target = _sample_pose(rng, building, kind, elevated, azimuth_span)
        if shared is None:
            width, height = sample_image_size(rng, long_side)
            focal = _focal_length(rng, building, kind, center, width, height)
            camera = make_camera(index + 1, models[index], width, height, focal, rng)
        else:  # its own camera id (the writer's camera_id == image_id), the shared intrinsics
            camera = pycolmap.Camera.create_from_model_name(index + 1, ONE_CAMERA_MODEL, 1.0, shared.width, shared.height)
            camera.params = shared.params.copy()
        rotation = look_at_rotation(center, target, np.deg2rad(rng.normal(0, 1.5)))
        view = View(index + 1, camera, rotation, center, kind, elevated)
        view.max_normalized_radius = max_normalized_radius(camera)
        views.append(view)
    return views


def _one_camera(rng, long_side):
    """A camera with a 35 mm lens's 54-degree view across the long side, as one photographer's."""
    width, height = sample_image_size(rng, long_side)
    focal = (max(width, height) / 2) / np.tan(np.deg2rad(ONE_CAMERA_FOV_DEG) / 2)
    return make_camera(1, ONE_CAMERA_MODEL, width, height, focal, rng)


def _focal_length(rng, building, kind, center, width, height):
    """Full views frame the building's bounding sphere; close-ups use a 35-55 degree field of view."""
    if kind == "detail":
        half_fov = np.deg2rad(rng.uniform(35, 55)) / 2
        return (max(width, height) / 2) / np.tan(half_fov)
    distance = np.linalg.norm(building.look_at - center)
    angular_radius = np.arcsin(min(0.95, building.bounding_radius / distance))
    fill = rng.uniform(1.0, 1.45)  # the bounding sphere is loose: > 1 frames the building tightly
    half_fov = min(np.arctan(np.tan(angular_radius) / fill), np.deg2rad(35))  # over the shorter side
    return (min(width, height) / 2) / np.tan(half_fov)
