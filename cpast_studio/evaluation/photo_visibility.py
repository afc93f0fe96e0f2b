"""Which surface points a set of photos sees: projection into each photo and a depth test against
the surface itself, so a wall behind the building does not count as seen through it.

The depth buffer is splatted from dense samples of the occluding surface (no ray-tracing library
needed) and closed by a 3 x 3 minimum filter, at a resolution where the samples of the nearest
surfaces lie about a pixel apart (so no hole lets a wall behind show through), up to
BUFFER_SIZE pixels on the long side. A point counts as seen by a photo when it projects inside
it, in front of the camera, and no more than `tolerance`, plus the depth a slanted surface spans
over a few buffer pixels, behind the nearest surface there.
Used for the color scores split by whether a color photo sees the ground truth (ns-eval-mesh
--data) and for the per-vertex color confidence of ns-extract-mesh.
"""

from __future__ import annotations

import numpy as np
import torch
import trimesh
from scipy.ndimage import minimum_filter

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.evaluation.mesh_metrics import sample_surface

OCCLUDER_SAMPLES = 2_000_000
"""Samples of the occluding surface splatted into each depth buffer (a few per buffer pixel of a building)."""
BUFFER_SIZE = 1024
"""Longest side of a depth buffer, pixels."""
NEAR_QUANTILE = 0.01
"""The depth (quantile of the samples in view) whose sample spacing sets the buffer's resolution."""
SLANT_PIXELS = 4.0
"""Depth slack in buffer pixels at the point's distance: the 3 x 3 filter on a surface up to 70 degrees to the view."""
NEAR = 1e-6
"""Points closer to the camera than this (scene units) are behind it."""


def project(points: np.ndarray, cameras: Cameras, index: int) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates [n, 2] (x, y; centers at +0.5) and depths [n] of points [n, 3] in photo
    `index` (pinhole, OpenCV axes: x right, y down, z forward)."""
    pose = cameras.camera_to_worlds[index].double().cpu().numpy()  # [3, 4]
    in_camera = (points - pose[:, 3]) @ pose[:, :3]  # [n, 3]
    depth = in_camera[:, 2]
    safe_depth = np.where(depth > NEAR, depth, 1.0)
    pixels = np.stack([float(cameras.fx[index]) * in_camera[:, 0] / safe_depth + float(cameras.cx[index]),
                       float(cameras.fy[index]) * in_camera[:, 1] / safe_depth + float(cameras.cy[index])], axis=1)
    return pixels, depth


def _pixel_cells(pixels: np.ndarray, depth: np.ndarray, width: int, height: int) -> tuple[np.ndarray, np.ndarray]:
    """[n] bool: in front of the camera and inside the photo; [k] flat pixel index of those."""
    columns, rows = np.floor(pixels[:, 0]).astype(np.int64), np.floor(pixels[:, 1]).astype(np.int64)
    inside = (depth > NEAR) & (columns >= 0) & (columns < width) & (rows >= 0) & (rows < height)
    return inside, rows[inside] * width + columns[inside]


def buffer_camera(occluder_points: np.ndarray, spacing: float, cameras: Cameras, index: int) -> Cameras:
    """Photo `index` rescaled so that samples `spacing` apart at the near surfaces in view land
    about a pixel apart (at most BUFFER_SIZE pixels on the long side)."""
    camera = cameras[[index]]
    pixels, depth = project(occluder_points, camera, 0)
    inside, _ = _pixel_cells(pixels, depth, int(camera.width[0]), int(camera.height[0]))
    near = float(np.quantile(depth[inside], NEAR_QUANTILE)) if inside.any() else 1.0
    longest = max(int(camera.width[0]), int(camera.height[0]))
    factor = min(BUFFER_SIZE / longest, near / (spacing * float(camera.fx[0])))
    return camera.rescaled(torch.full((1,), factor, dtype=camera.fx.dtype))


def depth_buffer(occluder_points: np.ndarray, camera: Cameras) -> np.ndarray:
    """[height, width] nearest depth of the occluding surface's samples [m, 3] in a one-photo
    `camera` (inf where none lands), closed by a 3 x 3 minimum filter."""
    width, height = int(camera.width[0]), int(camera.height[0])
    pixels, depth = project(occluder_points, camera, 0)
    inside, cells = _pixel_cells(pixels, depth, width, height)
    buffer = np.full(width * height, np.inf)
    np.minimum.at(buffer, cells, depth[inside])
    return minimum_filter(buffer.reshape(height, width), size=3, mode="nearest")


def seen_by_photos(points: np.ndarray, occluder: trimesh.Trimesh, cameras: Cameras, photo_indices,
                   tolerance: float, seed: int = 0) -> np.ndarray:
    """[n] int: how many of the photos `photo_indices` see each point [n, 3]. Points, occluder
    and cameras in one frame; `tolerance` (that frame's units) how far behind the nearest surface
    a point may lie and still count as on it."""
    counts = np.zeros(len(points), dtype=np.int64)
    if len(photo_indices) == 0 or len(points) == 0:
        return counts
    occluder_points = sample_surface(occluder, OCCLUDER_SAMPLES, seed).points  # [m, 3]
    spacing = float(np.sqrt(occluder.area / OCCLUDER_SAMPLES))
    for index in photo_indices:
        camera = buffer_camera(occluder_points, spacing, cameras, int(index))
        buffer = depth_buffer(occluder_points, camera).reshape(-1)
        pixels, depth = project(points, camera, 0)
        inside, cells = _pixel_cells(pixels, depth, int(camera.width[0]), int(camera.height[0]))
        slack = tolerance + SLANT_PIXELS * depth[inside] / float(camera.fx[0])  # [k]
        visible = np.zeros(len(points), dtype=bool)
        visible[inside] = depth[inside] <= buffer[cells] + slack
        counts += visible
    return counts
