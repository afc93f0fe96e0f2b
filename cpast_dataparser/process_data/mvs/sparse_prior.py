"""Starting planes from the sparse points (ACMP's planar prior, used here to start PatchMatch):
the points a photo observes, projected into it and triangulated (Delaunay, in the image), give
each pixel inside a triangle the plane through the triangle's three points. Where a triangle
spans a depth edge its plane is wrong and loses to the random planes on cost; where it lies on
a surface, slanted ones included (the ground seen at a grazing angle), PatchMatch starts close
to the answer instead of waiting for a lucky random plane."""

from __future__ import annotations

import numpy as np
import torch
from scipy.spatial import Delaunay, QhullError

from cpast_dataparser.process_data.mvs.patch_match import DepthNormalMap
from cpast_dataparser.process_data.mvs.views import StereoView

MIN_POINTS = 3


def planes_from_points(view: StereoView, points: np.ndarray, device: torch.device) -> DepthNormalMap:
    """Depth [H, W] (0 outside every triangle) and normal [H, W, 3] from world points [n, 3]."""
    height, width = view.height, view.width
    depth, normal = np.zeros((height, width)), np.zeros((height, width, 3))
    local = points @ view.cam_from_world[:, :3].T + view.cam_from_world[:, 3]  # [n, 3] camera frame
    local = local[local[:, 2] > 0]
    projected = local @ view.intrinsics.T
    pixels = projected[:, :2] / projected[:, 2:3]
    inside = (pixels >= 0).all(axis=1) & (pixels[:, 0] < width) & (pixels[:, 1] < height)
    local, pixels = local[inside], pixels[inside]
    if len(local) >= MIN_POINTS:
        try:
            triangulation = Delaunay(pixels)
        except QhullError:  # all points on a line
            triangulation = None
        if triangulation is not None:
            _fill(triangulation, local, view, depth, normal)
    as_tensor = lambda array: torch.as_tensor(array, dtype=torch.float32, device=device)  # noqa: E731
    return DepthNormalMap(as_tensor(depth), as_tensor(normal), torch.full((height, width), float("inf"), device=device))


def _fill(triangulation: Delaunay, local: np.ndarray, view: StereoView, depth: np.ndarray, normal: np.ndarray) -> None:
    height, width = depth.shape
    columns, rows = np.meshgrid(np.arange(width) + 0.5, np.arange(height) + 0.5)
    centers = np.stack([columns.ravel(), rows.ravel()], axis=1)  # [H * W, 2]
    simplex = triangulation.find_simplex(centers)  # [H * W], -1 outside
    corners = local[triangulation.simplices]  # [t, 3, 3]
    normals = np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0])  # [t, 3]
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    normals *= -np.sign(np.sum(normals * corners[:, 0], axis=1, keepdims=True))  # towards the camera
    inv = np.linalg.inv(view.intrinsics)
    rays = np.c_[centers, np.ones(len(centers))] @ inv.T  # [H * W, 3]
    covered = np.flatnonzero(simplex >= 0)
    plane_normal = normals[simplex[covered]]
    with np.errstate(divide="ignore", invalid="ignore"):
        pixel_depth = np.sum(plane_normal * corners[simplex[covered], 0], axis=1) / np.sum(plane_normal * rays[covered], axis=1)
    good = np.isfinite(pixel_depth) & (pixel_depth > 0)
    depth.reshape(-1)[covered[good]] = pixel_depth[good]
    normal.reshape(-1, 3)[covered[good]] = plane_normal[good]
