"""Exported meshes: moved between frames, written to PLY.

A mesh in a georeferenced frame (LiDAR coordinates ~1e6 m, a building ~1e2 m) loses its
centimetres in float32 (a step of 0.5 m at 5.8e6), the only precision trimesh writes, so such
meshes are written with double-precision vertices.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path
from typing import Dict, Optional

import numpy as np
import trimesh

FLOAT32_RELATIVE_ERROR = 1e-6
"""Largest float32 rounding of a vertex, as a share of the mesh's size, before doubles are written."""


def transform_mesh(mesh: trimesh.Trimesh, matrix: np.ndarray) -> trimesh.Trimesh:
    """The mesh with vertices x -> A x + b ([A | b] = matrix [4, 4] or [3, 4], float64).

    Keeps vertex colors; reverses the face winding when the map flips handedness, so normals
    keep pointing outwards."""
    matrix = np.asarray(matrix, dtype=np.float64)
    vertices = np.asarray(mesh.vertices, dtype=np.float64) @ matrix[:3, :3].T + matrix[:3, 3]  # [v, 3]
    faces = np.asarray(mesh.faces)
    if np.linalg.det(matrix[:3, :3]) < 0:
        faces = faces[:, ::-1]
    colors = mesh.visual.vertex_colors if mesh.visual.kind == "vertex" else None
    return trimesh.Trimesh(vertices, np.ascontiguousarray(faces), vertex_colors=colors, process=False)


def transform_mesh_to_world(mesh: trimesh.Trimesh, transform_3x4: np.ndarray, scale: float) -> trimesh.Trimesh:
    """Map a mesh from the normalized frame (normalized = scale * (R @ world + t), with
    transform_3x4 = [R | t]) back to the world frame: world = R^-1 (normalized / scale - t)."""
    transform_3x4 = np.asarray(transform_3x4, dtype=np.float64)
    rotation_inverse = np.linalg.inv(transform_3x4[:, :3])  # [3, 3]
    world_from_normalized = np.c_[rotation_inverse / scale, -rotation_inverse @ transform_3x4[:, 3]]  # [3, 4]
    return transform_mesh(mesh, world_from_normalized)


def save_mesh(mesh: trimesh.Trimesh, path: str | Path, vertex_properties: Optional[Dict[str, np.ndarray]] = None) -> None:
    """Write the mesh as binary PLY with its vertex colors, atomically: a temporary file in
    the same folder is renamed over path, so an existing file is never left half-written.
    Vertices are float32, or float64 where float32 would round them by more than
    FLOAT32_RELATIVE_ERROR of the mesh's size. `vertex_properties`: more uchar per-vertex
    properties ([v] arrays), by name."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doubles = needs_doubles(mesh.vertices)
    if doubles or vertex_properties:
        payload = _ply(mesh, doubles, vertex_properties or {})
    else:
        payload = mesh.export(file_type="ply", encoding="binary")
    file_descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(file_descriptor, "wb") as file:
            file.write(payload)
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def needs_doubles(vertices: np.ndarray) -> bool:
    vertices = np.asarray(vertices, dtype=np.float64)  # [v, 3]
    if len(vertices) == 0:
        return False
    size = float(np.linalg.norm(np.ptp(vertices, axis=0))) or 1.0
    rounding = float(np.abs(vertices.astype(np.float32).astype(np.float64) - vertices).max())
    return rounding > FLOAT32_RELATIVE_ERROR * size


def _ply(mesh: trimesh.Trimesh, doubles: bool, extra: Dict[str, np.ndarray]) -> bytes:
    """binary_little_endian PLY: double (or float) x, y, z, uchar red, green, blue, alpha if
    colored, the `extra` uchar properties, int faces."""
    position = "<f8" if doubles else "<f4"
    fields = [("x", position), ("y", position), ("z", position)]
    colored = mesh.visual.kind == "vertex"
    if colored:
        fields += [(name, "u1") for name in ("red", "green", "blue", "alpha")]
    fields += [(name, "u1") for name in extra]
    vertex = np.zeros(len(mesh.vertices), dtype=fields)
    for axis, name in enumerate("xyz"):
        vertex[name] = mesh.vertices[:, axis]
    if colored:
        for channel, name in enumerate(("red", "green", "blue", "alpha")):
            vertex[name] = mesh.visual.vertex_colors[:, channel]
    for name, values in extra.items():
        vertex[name] = values
    face = np.zeros(len(mesh.faces), dtype=[("count", "u1"), ("indices", "<i4", (3,))])
    face["count"], face["indices"] = 3, mesh.faces
    type_names = {"<f8": "double", "<f4": "float", "u1": "uchar"}
    properties = "".join(f"property {type_names[kind]} {name}\n" for name, kind in fields)
    header = (f"ply\nformat binary_little_endian 1.0\nelement vertex {len(vertex)}\n{properties}"
              f"element face {len(face)}\nproperty list uchar int vertex_indices\nend_header\n")
    return header.encode("ascii") + vertex.tobytes() + face.tobytes()
