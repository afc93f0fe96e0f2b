"""Seam-free, memory-bounded marching cubes for any SDF (method-agnostic mesh export).

Block scheme
------------
The bounding box is a regular grid of ``resolution`` cells per axis, i.e. ``resolution + 1``
vertices per axis; grid vertex (i, j, k) lies at ``lo + (i, j, k) * cell``. The cells are split
into blocks of at most ``block_size`` cells per edge. A block samples its ``(b + 1)^3`` vertices,
so two neighbouring blocks both sample the vertex layer they share. All samples come from one
set of per-axis coordinates, so a shared grid vertex gets the same position and the same SDF
value in both blocks, and marching cubes puts bit-identical surface vertices on the shared face.
Each block is meshed on its own, its vertices are shifted to global grid-index coordinates, and
after all blocks the identical vertices are merged: one surface, no seams or cracks.

Only one block of SDF values exists at a time ((128 + 1)^3 floats = 8.6 MB by default), so
resolution 1024 never allocates the full 1025^3 grid (4.3 GB). Blocks where the SDF keeps one
sign hold no surface and are skipped after sampling.

Closing the surface: the SDF is intersected with the sphere of ``sphere_radius`` (the max of
both SDFs) and the grid's outer vertex layer is treated as empty, so the mesh is closed
(watertight) even where the scene reaches past the sphere or the bounds. Faces are oriented
with normals pointing towards positive SDF (outwards), so a closed mesh has positive volume.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Callable, List, Optional, Tuple

import numpy as np
import torch
import trimesh
from skimage import measure
from torch import Tensor
from tqdm import tqdm

Bounds = Tuple[Tuple[float, float, float], Tuple[float, float, float]]
BlockStart = Tuple[int, int, int]

# |SDF| below this (in cells) is set to +this: no surface vertex lands exactly on a grid vertex.
_MIN_ABS_SDF_IN_CELLS = 1e-3


def _block_starts(resolution: int, block_size: int) -> List[BlockStart]:
    """First cell index (per axis) of every block."""
    starts = range(0, resolution, block_size)
    return [(i, j, k) for i in starts for j in starts for k in starts]


def _evaluate_in_batches(
    fn: Callable[[Tensor], Tensor], points: Tensor, batch_size: int, device: torch.device
) -> Tensor:
    """fn on points [n, 3] (n > 0), in batches on device, without grad: float32 on CPU [n, ...]."""
    results = []
    with torch.no_grad():
        for begin in range(0, points.shape[0], batch_size):
            batch = points[begin : begin + batch_size].to(device)  # [batch, 3]
            results.append(fn(batch).float().cpu())
    return torch.cat(results)


def _sample_block(
    sdf_fn: Callable[[Tensor], Tensor],
    axes: List[Tensor],
    start: BlockStart,
    block_size: int,
    sphere_radius: Optional[float],
    batch_size: int,
    device: torch.device,
) -> np.ndarray:
    """SDF on the block's grid vertices: [bx + 1, by + 1, bz + 1], x first."""
    block_axes = [axis[s : s + block_size + 1] for axis, s in zip(axes, start)]
    shape = tuple(len(axis) for axis in block_axes)
    points = torch.stack(torch.meshgrid(*block_axes, indexing="ij"), dim=-1).reshape(-1, 3)

    def clipped_sdf(batch: Tensor) -> Tensor:  # [batch, 3] -> [batch]
        sdf = sdf_fn(batch).reshape(-1)
        if sphere_radius is not None:  # intersect with the sphere: outside it is empty
            sdf = torch.maximum(sdf, batch.norm(dim=-1) - sphere_radius)
        return sdf

    sdf = _evaluate_in_batches(clipped_sdf, points, batch_size, device)  # [n]
    return sdf.numpy().reshape(shape)


def _close_and_nudge(
    sdf: np.ndarray, start: BlockStart, resolution: int, min_abs: float
) -> np.ndarray:
    """Treat the grid's outer vertex layer and NaNs as empty; move near-zero values off zero."""
    sdf = np.where(np.isnan(sdf) | (np.abs(sdf) < min_abs), np.float32(min_abs), sdf)
    for axis, s in enumerate(start):
        layers = np.moveaxis(sdf, axis, 0)  # a view: writes go to sdf
        if s == 0:
            layers[0] = np.maximum(layers[0], min_abs)
        if s + layers.shape[0] - 1 == resolution:
            layers[-1] = np.maximum(layers[-1], min_abs)
    return sdf


def _mesh_block(sdf: np.ndarray, start: BlockStart) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """Marching cubes on one block: (vertices [v, 3] in global grid-index units, faces [f, 3]),
    or None when the block holds no surface."""
    if sdf.min() > 0 or sdf.max() < 0:
        return None
    # skimage's default 'descent' (values fall towards the inside) winds faces so that their
    # normals point towards positive SDF, i.e. outwards.
    vertices, faces, _, _ = measure.marching_cubes(sdf, level=0.0, gradient_direction="descent")
    return vertices.astype(np.float64) + np.asarray(start, dtype=np.float64), faces


def _merge_block_meshes(
    block_meshes: List[Tuple[np.ndarray, np.ndarray]],
) -> Tuple[np.ndarray, np.ndarray]:
    """Concatenate blocks, merge the bit-identical vertices on shared block faces, drop faces
    that merging made degenerate: (vertices [v, 3], faces [f, 3])."""
    if not block_meshes:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    offsets = np.cumsum([0] + [len(vertices) for vertices, _ in block_meshes[:-1]])
    vertices = np.concatenate([vertices for vertices, _ in block_meshes])  # [v_all, 3]
    faces = np.concatenate([f + o for (_, f), o in zip(block_meshes, offsets)])  # [f, 3]
    unique_vertices, inverse = np.unique(vertices, axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[faces]
    distinct = (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
    distinct &= faces[:, 0] != faces[:, 2]
    return unique_vertices, faces[distinct]


def _vertex_colors(
    color_fn: Callable[[Tensor], Tensor],
    vertices: np.ndarray,
    batch_size: int,
    device: torch.device,
) -> np.ndarray:
    """RGBA uint8 colors [v, 4] from color_fn (rgb in [0, 1]) at the vertices [v, 3]."""
    if len(vertices) == 0:
        return np.zeros((0, 4), dtype=np.uint8)
    points = torch.from_numpy(vertices.astype(np.float32))  # [v, 3]
    rgb = _evaluate_in_batches(color_fn, points, batch_size, device)  # [v, 3]
    rgb = np.round(rgb.clamp(0.0, 1.0).numpy() * 255.0).astype(np.uint8)
    return np.concatenate([rgb, np.full((len(rgb), 1), 255, dtype=np.uint8)], axis=1)


def extract_mesh(
    sdf_fn: Callable[[Tensor], Tensor],
    color_fn: Optional[Callable[[Tensor], Tensor]],
    resolution: int = 512,
    bounds: Bounds = ((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)),
    sphere_radius: Optional[float] = 1.0,
    block_size: int = 128,
    batch_size: int = 65536,
    device: torch.device | str = "cpu",
    progress: bool = True,
) -> trimesh.Trimesh:
    """Zero level set of sdf_fn (positions [n, 3] -> sdf [n] or [n, 1], negative inside) in
    the normalized frame, as one seam-free mesh; vertex colors from color_fn (positions
    [n, 3] -> rgb [n, 3] in [0, 1]) unless it is None. See the module docstring."""
    device = torch.device(device)
    lo, hi = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
    cell = (hi - lo) / resolution  # [3]
    axes = [torch.from_numpy(np.linspace(lo[a], hi[a], resolution + 1)).float() for a in range(3)]
    min_abs = _MIN_ABS_SDF_IN_CELLS * float(cell.min())

    block_meshes = []
    for start in tqdm(_block_starts(resolution, block_size), desc="marching cubes", unit="block",
                      disable=not progress):
        sdf = _sample_block(sdf_fn, axes, start, block_size, sphere_radius, batch_size, device)
        block_mesh = _mesh_block(_close_and_nudge(sdf, start, resolution, min_abs), start)
        if block_mesh is not None:
            block_meshes.append(block_mesh)

    grid_vertices, faces = _merge_block_meshes(block_meshes)
    mesh = trimesh.Trimesh(lo + grid_vertices * cell, faces, process=False)
    mesh.remove_unreferenced_vertices()
    if color_fn is not None:
        mesh.visual.vertex_colors = _vertex_colors(color_fn, mesh.vertices, batch_size, device)
    return mesh


def transform_mesh_to_world(
    mesh: trimesh.Trimesh, transform_3x4: np.ndarray, scale: float
) -> trimesh.Trimesh:
    """Map a mesh from the normalized frame (normalized = scale * (R @ world + t), with
    transform_3x4 = [R | t]) back to the world frame: world = R^-1 (normalized / scale - t).

    Keeps vertex colors; reverses the face winding when the map flips handedness, so normals
    keep pointing outwards."""
    transform_3x4 = np.asarray(transform_3x4, dtype=np.float64)
    rotation_inverse = np.linalg.inv(transform_3x4[:, :3])  # [3, 3]
    translation = transform_3x4[:, 3]  # [3]
    vertices = (np.asarray(mesh.vertices) / scale - translation) @ rotation_inverse.T  # [v, 3]
    faces = np.asarray(mesh.faces)
    if np.linalg.det(rotation_inverse) / scale**3 < 0:
        faces = faces[:, ::-1]
    colors = mesh.visual.vertex_colors if mesh.visual.kind == "vertex" else None
    faces = np.ascontiguousarray(faces)
    return trimesh.Trimesh(vertices, faces, vertex_colors=colors, process=False)


def save_mesh(mesh: trimesh.Trimesh, path: str | Path) -> None:
    """Write the mesh as binary PLY with its vertex colors, atomically: a temporary file in
    the same folder is renamed over path, so an existing file is never left half-written."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    file_descriptor, temporary = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.name}.", suffix=".tmp"
    )
    try:
        with os.fdopen(file_descriptor, "wb") as file:
            file.write(mesh.export(file_type="ply", encoding="binary"))
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
