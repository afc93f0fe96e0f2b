"""What the ground truth says about dense points (used by benchmarks/dense.py): depth maps of the
ground-truth mesh seen from each photo (a z-buffer rasterizer in torch), which parts of its
surface two photos see, and how close and how complete a point cloud is.

The gt mesh of a synthetic scene is the surface a scan would have (examples/make_synthetic_scene.py);
the photos are those of the undistorted workspace (dense/sparse, PINHOLE, and dense/masks), so a
sample is seen by a photo where it projects inside it, not under its mask, faces it (cosine of
at least MIN_COSINE), and is no farther than the photo's gt depth there plus a tolerance.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import trimesh
from scipy.spatial import cKDTree

from cpast_studio.data.image_io import read_mask
from cpast_studio.evaluation.mesh_metrics import SurfaceIndex
from cpast_studio.utils.pycolmap_import import pycolmap

MIN_COSINE = 0.1
"""A surface seen more edge-on than this (cosine of the angle to the ray) counts as unseen, as the generator's visibility has it."""
DEPTH_TOLERANCE = 0.005
"""A sample counts as unoccluded within this fraction of the building's width behind the photo's gt depth."""
TRIANGLES_PER_BATCH = 4096


def gt_depth_map(mesh: trimesh.Trimesh, intrinsics: np.ndarray, cam_from_world: np.ndarray, width: int, height: int) -> np.ndarray:
    """float32 [height, width]: camera z of the nearest gt surface at each pixel center (inf where
    none). Triangles with a corner behind the camera are skipped (the ground under it)."""
    vertices = torch.as_tensor(mesh.vertices @ cam_from_world[:, :3].T + cam_from_world[:, 3], dtype=torch.float64)
    triangles = vertices[torch.as_tensor(mesh.faces)]  # [f, 3, 3]
    triangles = triangles[(triangles[..., 2] > 1e-6).all(dim=1)]
    projected = triangles @ torch.as_tensor(intrinsics, dtype=torch.float64).T
    corners = projected[..., :2] / projected[..., 2:3]  # [f, 3, 2] pixel coordinates
    inverse_depth = 1.0 / triangles[..., 2]  # [f, 3]: linear in the image
    buffer = torch.full((height * width,), float("inf"), dtype=torch.float64)
    for start in range(0, len(corners), TRIANGLES_PER_BATCH):
        _rasterize(corners[start:start + TRIANGLES_PER_BATCH], inverse_depth[start:start + TRIANGLES_PER_BATCH], width, height, buffer)
    return buffer.reshape(height, width).float().numpy()


def _rasterize(corners: torch.Tensor, inverse_depth: torch.Tensor, width: int, height: int, buffer: torch.Tensor) -> None:
    """Scatter-min the depth of triangles (corners [f, 3, 2], 1 / z [f, 3]) at the pixel centers they cover."""
    low = torch.clamp(torch.ceil(corners.min(dim=1).values - 0.5), min=0)  # [f, 2]: first pixel (x, y) whose center may be inside
    high = torch.minimum(torch.floor(corners.max(dim=1).values - 0.5), torch.tensor([width - 1.0, height - 1.0], dtype=corners.dtype))
    size = (high - low + 1).clamp(min=0)  # [f, 2]
    counts = (size[:, 0] * size[:, 1]).long()
    if counts.sum() == 0:
        return
    triangle = torch.repeat_interleave(torch.arange(len(corners)), counts)  # [p]
    first = torch.cumsum(counts, 0) - counts
    local = torch.arange(int(counts.sum())) - first[triangle]
    x = low[triangle, 0] + local % size[triangle, 0].long()
    y = low[triangle, 1] + torch.div(local, size[triangle, 0].long(), rounding_mode="floor")
    a, b, c = corners[triangle, 0], corners[triangle, 1], corners[triangle, 2]  # [p, 2] each
    point = torch.stack([x + 0.5, y + 0.5], dim=1)

    def edge(start, end, p):  # twice the signed area of (start, end, p)
        return (end[:, 0] - start[:, 0]) * (p[:, 1] - start[:, 1]) - (end[:, 1] - start[:, 1]) * (p[:, 0] - start[:, 0])

    area = edge(a, b, c)
    weights = torch.stack([edge(b, c, point), edge(c, a, point), edge(a, b, point)], dim=1) / area[:, None]  # [p, 3]
    inside = (weights >= -1e-9).all(dim=1) & (area.abs() > 1e-12)
    depth = 1.0 / (weights * inverse_depth[triangle]).sum(dim=1)
    pixel = (y * width + x).long()
    buffer.scatter_reduce_(0, pixel[inside], depth[inside], reduce="amin")


def seen_by_two(samples: np.ndarray, normals: np.ndarray, dense: Path, mesh: trimesh.Trimesh, width: float) -> np.ndarray:
    """bool [n]: gt surface samples [n, 3] (face normals [n, 3]) seen by at least two photos of
    the undistorted workspace `dense`."""

    reconstruction = pycolmap.Reconstruction(str(dense / "sparse"))
    seen = np.zeros(len(samples), dtype=np.int64)
    for image_id in sorted(reconstruction.reg_image_ids()):
        image = reconstruction.images[image_id]
        camera = reconstruction.cameras[image.camera_id]
        seen += _seen_by(samples, normals, image, camera, dense, mesh, width)
    return seen >= 2


def _seen_by(samples, normals, image, camera, dense: Path, mesh, width: float) -> np.ndarray:
    pose = np.asarray(image.cam_from_world().matrix())
    intrinsics = np.asarray(camera.calibration_matrix())
    depth_map = gt_depth_map(mesh, intrinsics, pose, camera.width, camera.height)
    local = samples @ pose[:, :3].T + pose[:, 3]  # [n, 3]
    z = local[:, 2]
    projected = local @ intrinsics.T
    with np.errstate(divide="ignore", invalid="ignore"):
        x, y = projected[:, 0] / projected[:, 2], projected[:, 1] / projected[:, 2]
    inside = (z > 0) & (x >= 0) & (x < camera.width) & (y >= 0) & (y < camera.height)
    column, row = np.clip(x, 0, camera.width - 1).astype(int), np.clip(y, 0, camera.height - 1).astype(int)
    to_camera = image.projection_center() - samples
    facing = np.sum(normals * to_camera, axis=1) >= MIN_COSINE * np.linalg.norm(to_camera, axis=1)
    unoccluded = z <= depth_map[row, column] + DEPTH_TOLERANCE * width
    mask_path = dense / "masks" / f"{image.name}.png"
    unmasked = read_mask(mask_path)[row, column] if mask_path.is_file() else np.ones(len(samples), dtype=bool)
    return inside & facing & unoccluded & unmasked


def accuracy(points: np.ndarray, mesh: trimesh.Trimesh, thresholds: np.ndarray) -> np.ndarray:
    """Percent of points [n, 3] within each threshold [k] of the gt surface."""
    distances, _, _ = SurfaceIndex(mesh).closest_points(points, float(thresholds.max()))
    return np.array([100.0 * np.mean(distances <= t) for t in thresholds]) if len(points) else np.zeros(len(thresholds))


def coverage(points: np.ndarray, samples: np.ndarray, thresholds: np.ndarray) -> np.ndarray:
    """Percent of gt samples [m, 3] with a point [n, 3] within each threshold [k]."""
    if len(points) == 0:
        return np.zeros(len(thresholds))
    distances, _ = cKDTree(points).query(samples, distance_upper_bound=float(thresholds.max()), workers=-1)
    return np.array([100.0 * np.mean(distances <= t) for t in thresholds])

