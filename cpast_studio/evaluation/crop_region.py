"""The region ns-eval-mesh scores: a box, and the part of a mesh inside it.

The box is either the ground truth's oriented bounding box, or an evaluation box given with the
scene (NeuralRecon-W's per-scene bounding box: the building from the ground to its top), as JSON
{"center": [3], "axes": [3, 3] (rows: the box's axes in the world frame), "half_extents": [3]}.
Either is enlarged by the crop margin on every side.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional

import numpy as np
import trimesh

from cpast_studio.utils.errors import CpastUserError


@dataclass
class CropBox:
    """A box enlarged by a margin; `box_from_world` centers and aligns it."""

    box_from_world: np.ndarray  # [4, 4]
    half_extents: np.ndarray  # [3], margin included
    margin: float
    source: str  # what the box is, for the report

    @classmethod
    def around(cls, box_from_world: np.ndarray, extents: np.ndarray, margin: float) -> "CropBox":
        """The gt's oriented bounding box (trimesh.bounds.oriented_bounds) enlarged by `margin`."""
        return cls(np.asarray(box_from_world, dtype=np.float64), np.asarray(extents) / 2 + margin, margin,
                   "gt oriented bounding box + margin")

    @classmethod
    def from_json(cls, box: dict, margin: float, source: str) -> "CropBox":
        axes = np.asarray(box["axes"], dtype=np.float64)  # [3, 3]
        box_from_world = np.eye(4)
        box_from_world[:3, :3] = axes
        box_from_world[:3, 3] = -axes @ np.asarray(box["center"], dtype=np.float64)
        return cls(box_from_world, np.asarray(box["half_extents"], dtype=np.float64) + margin, margin, source)

    def local(self, points: np.ndarray) -> np.ndarray:  # [..., 3] world -> [..., 3] box frame
        return points @ self.box_from_world[:3, :3].T + self.box_from_world[:3, 3]

    def contains(self, points: np.ndarray) -> np.ndarray:  # [n, 3] -> [n] bool
        return np.all(np.abs(self.local(points)) <= self.half_extents, axis=1)

    def may_cut(self, triangles: np.ndarray) -> np.ndarray:  # [f, 3, 3] -> [f] bool
        """Triangles not wholly inside whose bounds (in the box frame) overlap the box."""
        corners = self.local(triangles)  # [f, 3, 3]
        overlaps = np.all((corners.min(axis=1) <= self.half_extents) & (corners.max(axis=1) >= -self.half_extents), axis=1)
        inside = np.all(np.abs(corners) <= self.half_extents, axis=(1, 2))
        return overlaps & ~inside

    def to_json(self) -> dict:
        world_from_box = np.linalg.inv(self.box_from_world)
        return {"region": self.source, "margin": self.margin, "center": world_from_box[:3, 3].tolist(),
                "axes": world_from_box[:3, :3].T.tolist(), "half_extents": self.half_extents.tolist()}


def read_eval_box(path: Path) -> Optional[dict]:
    """The evaluation box in a JSON file: the file itself, or its "eval_box" (a scene.json); None
    when a scene.json has none. A malformed box is a CpastUserError naming the file."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as error:
        raise CpastUserError(f"{path}: cannot read JSON ({type(error).__name__})") from error
    box = data.get("eval_box", data if "half_extents" in data else None) if isinstance(data, dict) else None
    if box is None:
        return None
    try:
        axes, center, half = (np.asarray(box[key], dtype=np.float64) for key in ("axes", "center", "half_extents"))
    except (KeyError, TypeError, ValueError) as error:
        raise CpastUserError(f"{path}: the evaluation box needs center, axes and half_extents ({error})") from error
    if axes.shape != (3, 3) or center.shape != (3,) or half.shape != (3,) or not np.all(half > 0):
        raise CpastUserError(f"{path}: the evaluation box needs center [3], axes [3, 3] and positive half_extents [3]")
    if not np.allclose(axes @ axes.T, np.eye(3), atol=1e-6):
        raise CpastUserError(f"{path}: the evaluation box's axes are not orthonormal")
    return box


def crop_mesh(mesh: trimesh.Trimesh, crop: CropBox, max_edge: float, name: str) -> trimesh.Trimesh:
    """The part of `mesh` in the crop region: faces whose centroid lies inside, except that faces
    longer than `max_edge` which the boundary cuts are clipped to it exactly (a ground plane of a
    few large triangles). A CpastUserError when nothing is inside."""
    triangles = mesh.triangles  # [f, 3, 3]
    longest_edges = np.linalg.norm(triangles - np.roll(triangles, 1, axis=1), axis=2).max(axis=1)  # [f]
    clipped = crop.may_cut(triangles) & (longest_edges > max_edge)  # [f]
    inside = crop.contains(mesh.triangles_center) & ~clipped  # [f]
    if inside.all():
        return mesh
    parts = [mesh.submesh([np.flatnonzero(inside)], append=True)] if inside.any() else []
    if clipped.any():
        parts.append(clip_faces(mesh, np.flatnonzero(clipped), crop))
    parts = [part for part in parts if len(part.faces)]
    if not parts:
        raise CpastUserError(f"no {name} face inside the evaluated region: are both meshes in one frame?")
    return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)


def clip_faces(mesh: trimesh.Trimesh, face_ids: np.ndarray, crop: CropBox) -> trimesh.Trimesh:
    """The parts of faces `face_ids` inside the crop box (Sutherland-Hodgman against its six
    planes, fan-triangulated), with vertex colors interpolated or face colors kept."""
    kind = mesh.visual.kind
    vertices, faces, colors, count = [], [], [], 0
    for face in face_ids:
        corners = mesh.vertices[mesh.faces[face]]  # [3, 3]
        attributes = corners if kind != "vertex" else np.c_[corners, mesh.visual.vertex_colors[mesh.faces[face]]]
        polygon = _clip_polygon(attributes, crop)  # [n, 3 (+4)]
        if polygon is None:
            continue
        vertices.append(polygon)
        faces.extend([count, count + i, count + i + 1] for i in range(1, len(polygon) - 1))
        count += len(polygon)
        if kind == "face":
            colors.extend([mesh.visual.face_colors[face]] * (len(polygon) - 2))
    if not vertices:
        return trimesh.Trimesh()
    points = np.concatenate(vertices)  # [v, 3 (+4)]
    if kind == "vertex":
        return trimesh.Trimesh(points[:, :3], faces, vertex_colors=np.round(points[:, 3:]).astype(np.uint8), process=False)
    if kind == "face":
        return trimesh.Trimesh(points, faces, face_colors=np.asarray(colors), process=False)
    return trimesh.Trimesh(points, faces, process=False)


def _clip_polygon(polygon: np.ndarray, crop: CropBox) -> Optional[np.ndarray]:
    """Rows [n, d] (xyz first, then attributes interpolated alike) clipped to the box; None if empty."""
    for axis in range(3):
        for sign in (1.0, -1.0):
            inside = crop.half_extents[axis] - sign * crop.local(polygon[:, :3])[:, axis]  # [n], >= 0 inside
            kept = []
            for i in range(len(polygon)):
                j = (i + 1) % len(polygon)
                if inside[i] >= 0:
                    kept.append(polygon[i])
                if (inside[i] >= 0) != (inside[j] >= 0):
                    kept.append(polygon[i] + inside[i] / (inside[i] - inside[j]) * (polygon[j] - polygon[i]))
            if len(kept) < 3:
                return None
            polygon = np.asarray(kept)
    return polygon

