"""The scene's fixed elements, in the dataparser's normalized frame: the training photos as
frustums, the dense points, the scene sphere, and where a browser starts looking from."""

from __future__ import annotations

from typing import Callable, List, Sequence

import cv2
import numpy as np

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.utils.camera_paths import scene_up_axis
from cpast_studio.viewer.view_cameras import ViewState, photo_view

THUMBNAIL_SIZE = 128  # longest side of a frustum's photo, pixels
GRAY_FRUSTUM = (150, 150, 150)  # frustums of gray photos: gray lines, gray pictures
COLOR_FRUSTUM = (230, 90, 20)  # frustums of color photos stand out
SPHERE_COLOR = (120, 120, 120)
START_VIEW_BACK, START_VIEW_UP = 1.6, 0.5  # the start view: the first photo's center times 1.6, raised


def thumbnail(rgb: np.ndarray) -> np.ndarray:  # uint8 [h, w, 3] -> [<= THUMBNAIL_SIZE, ...]
    height, width = rgb.shape[:2]
    factor = min(1.0, THUMBNAIL_SIZE / max(height, width))
    size = (max(1, round(width * factor)), max(1, round(height * factor)))
    return np.ascontiguousarray(cv2.resize(rgb, size, interpolation=cv2.INTER_AREA))


def add_photo_frustums(
    server, cameras: Cameras, photos: Sequence[np.ndarray], is_gray: Sequence[bool], scale: float,
    on_click: Callable[[object, ViewState], None],
) -> List[object]:
    """One frustum per training photo, showing the photo as the model sees it (a gray photo's
    luminance); `on_click(client, view)` when a browser clicks one."""
    handles = []
    for index in range(len(cameras)):
        view = photo_view(cameras, index)
        handle = server.scene.add_camera_frustum(
            f"/photos/{index:04d}", fov=view.fov, aspect=view.aspect, scale=scale,
            color=GRAY_FRUSTUM if is_gray[index] else COLOR_FRUSTUM, image=thumbnail(photos[index]),
            wxyz=np.array(view.wxyz), position=np.array(view.position),
        )
        handle.on_click(lambda event, view=view: on_click(event.client, view))
        handles.append(handle)
    return handles


def add_dense_points(server, positions: np.ndarray, colors: np.ndarray, max_points: int, point_size: float) -> None:
    """A random subset of at most `max_points` of the dense points (the same one every time)."""
    keep = np.random.default_rng(0).permutation(len(positions))[:max_points]
    server.scene.add_point_cloud("/dense_points", positions[keep], colors[keep], point_size=point_size)


def add_scene_sphere(server, radius: float) -> None:
    """The sphere the model reconstructs (everything outside is background), as a wireframe."""
    server.scene.add_icosphere("/scene_sphere", radius=radius, color=SPHERE_COLOR, subdivisions=2, wireframe=True)


def set_start_view(server, cameras: Cameras) -> None:
    """The scene's up is the photos' average up; a browser starts behind and above the first
    photo (so that its frustum is in view), looking at the scene center."""
    up = scene_up_axis(cameras).numpy()
    first = cameras.camera_to_worlds[0, :, 3].double().numpy()
    server.scene.set_up_direction(up)
    server.initial_camera.position = START_VIEW_BACK * first + START_VIEW_UP * np.linalg.norm(first) * up
    server.initial_camera.look_at = np.zeros(3)
    server.initial_camera.up = up


def move_to_view(client, view: ViewState) -> None:
    """Put a browser's camera where `view` is: same center, orientation and field of view; it
    then orbits around the point as far ahead as the scene center is."""
    position = np.array(view.position)
    look_at, up = view.look_at_and_up(max(float(np.linalg.norm(position)), 1e-3))
    with client.atomic():
        client.camera.position = position
        client.camera.look_at = look_at
        client.camera.up_direction = up
        client.camera.fov = view.fov
