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

Sampling only near the surface: a coarse pass first samples the SDF at every
``coarse_stride``-th grid vertex (129^3 samples at resolution 1024). If |grad SDF| <= L
(``lipschitz_bound``), the SDF anywhere in a coarse cell differs from that of its nearest corner
by at most L times half the cell's diagonal, so a cell whose 8 corners all exceed that margin
(all positive, or all negative) keeps that sign everywhere and holds no surface. Each block then
samples only the grid vertices of its open (not proven) coarse cells; the others get the sign of
their cell, which makes marching cubes put nothing there, so the mesh is the one of the full
grid. A block without open cells is skipped. An exact SDF has L = 1; the default L = 2 leaves a
margin for learned SDFs, whose gradient the eikonal term keeps near 1. Negative cells on the
grid's outer layer stay open, since closing the surface puts faces there.

Closing the surface: the SDF is intersected with the sphere of ``sphere_radius`` (the max of
both SDFs) and the grid's outer vertex layer is treated as empty, so the mesh is closed
(watertight) even where the scene reaches past the sphere or the bounds. Faces are oriented
with normals pointing towards positive SDF (outwards), so a closed mesh has positive volume.
"""

from __future__ import annotations

import math
from typing import Callable, List, NamedTuple, Optional, Tuple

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


def _clipped(sdf_fn: Callable[[Tensor], Tensor], sphere_radius: Optional[float]) -> Callable[[Tensor], Tensor]:
    """sdf_fn as [batch] values, intersected with the sphere (outside it is empty)."""

    def clipped_sdf(batch: Tensor) -> Tensor:  # [batch, 3] -> [batch]
        sdf = sdf_fn(batch).reshape(-1)
        if sphere_radius is not None:
            sdf = torch.maximum(sdf, batch.norm(dim=-1) - sphere_radius)
        return sdf

    return clipped_sdf


def evaluate_in_batches(
    fn: Callable[[Tensor], Tensor], points: Tensor, batch_size: int, device: torch.device
) -> Tensor:
    """fn on points [n, 3] (n > 0), in batches on device, without grad: float32 on CPU [n, ...]."""
    results = []
    with torch.no_grad():
        for begin in range(0, points.shape[0], batch_size):
            batch = points[begin : begin + batch_size].to(device)  # [batch, 3]
            results.append(fn(batch).float().cpu())
    return torch.cat(results)


def _grid_points(grid_axes: List[Tensor]) -> Tensor:  # [len x, len y, len z, 3], x first
    return torch.stack(torch.meshgrid(*grid_axes, indexing="ij"), dim=-1)


class _CoarsePass(NamedTuple):
    """The SDF at every coarse_stride-th grid vertex, and the margin that proves a coarse cell
    single-signed (see the module docstring)."""

    index: np.ndarray  # [c] grid vertex indices of the coarse samples along each axis
    values: np.ndarray  # [c, c, c] clipped SDF there
    margin: float


def _coarse_pass(sdf_fn, axes: List[Tensor], resolution: int, stride: int, margin: float, batch_size: int, device) -> _CoarsePass:
    index = np.unique(np.r_[np.arange(0, resolution + 1, stride), resolution])
    points = _grid_points([axis[index] for axis in axes])
    values = evaluate_in_batches(sdf_fn, points.reshape(-1, 3), batch_size, device).numpy()
    return _CoarsePass(index, values.reshape(points.shape[:3]), margin)


def _cell_extremes(corners: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:  # [a + 1, b + 1, c + 1] -> 2 x [a, b, c]
    """Min and max over the 8 corners of every cell."""
    a, b, c = (size - 1 for size in corners.shape)
    shifted = [corners[x : x + a, y : y + b, z : z + c] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    return np.minimum.reduce(shifted), np.maximum.reduce(shifted)


def _block_plan(coarse: Optional[_CoarsePass], start: BlockStart, block_size: int, resolution: int) -> Optional[Tuple[np.ndarray, np.ndarray]]:
    """Which of the block's grid vertices to sample ([bx + 1, by + 1, bz + 1] bool) and the value
    of the others (the sign of their coarse cell, times the margin); None when the coarse pass
    proves the whole block empty. A vertex is sampled when any coarse cell around it is open;
    without a coarse pass, every vertex is."""
    ends = [min(s + block_size, resolution) for s in start]
    if coarse is None:
        shape = tuple(e - s + 1 for s, e in zip(start, ends))
        return np.ones(shape, dtype=bool), np.empty(shape, dtype=np.float32)
    picks = [np.flatnonzero((coarse.index >= s) & (coarse.index <= e)) for s, e in zip(start, ends)]
    low, high = _cell_extremes(coarse.values[np.ix_(*picks)])  # [a, b, c] coarse cells of the block
    on_outer_layer = np.zeros(low.shape, dtype=bool)  # closing the surface puts faces there
    for axis, (s, e) in enumerate(zip(start, ends)):
        layers = np.moveaxis(on_outer_layer, axis, 0)  # a view
        layers[0] |= s == 0
        layers[-1] |= e == resolution
    positive = low > coarse.margin
    open_cells = ~(positive | ((high < -coarse.margin) & ~on_outer_layer))
    if not open_cells.any():
        return None
    lengths = [np.diff(coarse.index[pick]) for pick in picks]  # fine cells per coarse cell
    fine_open, fine_sign = open_cells, np.where(positive, 1.0, -1.0).astype(np.float32)
    for axis in range(3):
        fine_open = np.repeat(fine_open, lengths[axis], axis=axis)
        fine_sign = np.repeat(fine_sign, lengths[axis], axis=axis)  # [bx, by, bz]
    padded = np.pad(fine_open, 1)
    bx, by, bz = fine_open.shape
    sampled = np.logical_or.reduce([padded[x : x + bx + 1, y : y + by + 1, z : z + bz + 1] for x in (0, 1) for y in (0, 1) for z in (0, 1)])
    return sampled, np.pad(fine_sign, ((0, 1),) * 3, mode="edge") * np.float32(coarse.margin)


def _sample_block(sdf_fn, block_axes: List[Tensor], plan: Tuple[np.ndarray, np.ndarray], batch_size: int, device) -> np.ndarray:
    """SDF on the block's grid vertices [bx + 1, by + 1, bz + 1], x first: sampled where the
    plan says, the plan's values elsewhere."""
    sampled, sdf = plan
    points = _grid_points(block_axes)[torch.from_numpy(sampled)]  # [m, 3]
    sdf[sampled] = evaluate_in_batches(sdf_fn, points, batch_size, device).numpy()
    return sdf


def _block_axes(axes: List[Tensor], start: BlockStart, block_size: int) -> List[Tensor]:
    """Coordinates of the block's grid vertices: [bx + 1], [by + 1], [bz + 1]."""
    return [axis[s : s + block_size + 1] for axis, s in zip(axes, start)]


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
    rgb = evaluate_in_batches(color_fn, points, batch_size, device)  # [v, 3]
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
    coarse_stride: int = 8,
    lipschitz_bound: float = 2.0,
) -> trimesh.Trimesh:
    """Zero level set of sdf_fn (positions [n, 3] -> sdf [n] or [n, 1], negative inside) in
    the normalized frame, as one seam-free mesh; vertex colors from color_fn (positions
    [n, 3] -> rgb [n, 3] in [0, 1]) unless it is None. Blocks that a coarse pass (a sample
    every coarse_stride cells; 0: none) proves empty, assuming |grad SDF| <= lipschitz_bound,
    are skipped. See the module docstring."""
    device = torch.device(device)
    lo, hi = np.asarray(bounds[0], dtype=np.float64), np.asarray(bounds[1], dtype=np.float64)
    cell = (hi - lo) / resolution  # [3]
    axes = [torch.from_numpy(np.linspace(lo[a], hi[a], resolution + 1)).float() for a in range(3)]
    min_abs = _MIN_ABS_SDF_IN_CELLS * float(cell.min())
    clipped_sdf = _clipped(sdf_fn, sphere_radius)
    coarse = None
    if coarse_stride > 0:
        coarse_stride = math.gcd(coarse_stride, block_size)  # coarse samples on every block's corners
        margin = lipschitz_bound * 0.5 * float(np.linalg.norm(coarse_stride * cell))  # half a coarse diagonal
        coarse = _coarse_pass(clipped_sdf, axes, resolution, coarse_stride, margin, batch_size, device)

    block_meshes = []
    for start in tqdm(_block_starts(resolution, block_size), desc="marching cubes", unit="block", disable=not progress):
        plan = _block_plan(coarse, start, block_size, resolution)
        if plan is None:
            continue  # proven empty
        sdf = _sample_block(clipped_sdf, _block_axes(axes, start, block_size), plan, batch_size, device)
        block_mesh = _mesh_block(_close_and_nudge(sdf, start, resolution, min_abs), start)
        if block_mesh is not None:
            block_meshes.append(block_mesh)

    grid_vertices, faces = _merge_block_meshes(block_meshes)
    mesh = trimesh.Trimesh(lo + grid_vertices * cell, faces, process=False)
    mesh.remove_unreferenced_vertices()
    if color_fn is not None:
        mesh.visual.vertex_colors = _vertex_colors(color_fn, mesh.vertices, batch_size, device)
    return mesh
