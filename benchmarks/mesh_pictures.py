"""Pictures of meshes without OpenGL: dense surface samples splatted into a z-buffer, shaded by
their normals and colored by the mesh's vertex colors."""

from __future__ import annotations

from pathlib import Path
from typing import List, Sequence

import numpy as np
import trimesh


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:  # [3, 3] world -> camera rows
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    return np.stack([right, down, forward])


def view_directions(mesh: trimesh.Trimesh, up: np.ndarray, count: int = 3) -> List[np.ndarray]:
    """Unit vectors from the mesh center towards the eye: around the up axis, 25 degrees above it."""
    up = up / np.linalg.norm(up)
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    side = np.cross(up, helper)
    side /= np.linalg.norm(side)
    other = np.cross(up, side)
    elevation = np.radians(25.0)
    return [
        np.cos(elevation) * (np.cos(a) * side + np.sin(a) * other) + np.sin(elevation) * up
        for a in np.linspace(0, 2 * np.pi, count, endpoint=False) - np.pi / 2
    ]


def render_mesh(mesh: trimesh.Trimesh, direction: np.ndarray, up: np.ndarray, size: int = 320, num_samples: int = 400_000) -> np.ndarray:
    """An RGB picture [size, size, 3] uint8 of the mesh seen from `direction` (white background)."""
    image = np.full((size, size, 3), 255, dtype=np.uint8)
    if len(mesh.faces) == 0:
        return image
    points, face_index = trimesh.sample.sample_surface(mesh, num_samples, seed=0)
    normals = mesh.face_normals[face_index]  # [n, 3]
    if mesh.visual.kind == "vertex":
        colors = mesh.visual.vertex_colors[mesh.faces[face_index], :3].mean(axis=1) / 255.0  # [n, 3]
    else:
        colors = np.full((len(points), 3), 0.8)
    center, radius = mesh.bounds.mean(axis=0), np.linalg.norm(mesh.extents) / 2
    eye = center + direction / np.linalg.norm(direction) * radius * 3.0
    rotation = _look_at(eye, center, up)
    camera_points = (points - eye) @ rotation.T  # [n, 3]
    focal = size / 2 / np.tan(np.radians(20.0))
    in_front = camera_points[:, 2] > 1e-6
    pixel = camera_points[:, :2] / camera_points[:, 2:3].clip(1e-6) * focal + size / 2
    x, y = pixel[:, 0].astype(int), pixel[:, 1].astype(int)
    keep = in_front & (x >= 0) & (x < size) & (y >= 0) & (y < size)
    flat = y[keep] * size + x[keep]
    depth = camera_points[keep, 2]
    # Nearest sample per pixel: sort by depth, far first, so later (nearer) writes win.
    order = np.argsort(-depth)
    light = -rotation[2] + 0.5 * rotation[1] * -1
    shading = 0.35 + 0.65 * np.abs(normals[keep] @ (light / np.linalg.norm(light)))
    shaded = np.clip(colors[keep] * shading[:, None], 0, 1)
    image.reshape(-1, 3)[flat[order]] = (shaded[order] * 255).astype(np.uint8)
    return image


def save_mesh_pictures(meshes: Sequence[trimesh.Trimesh], labels: Sequence[str], up: np.ndarray, path: Path, size: int = 256) -> None:
    """One row per mesh, three views each, with its label: a side-by-side comparison picture."""
    import cv2

    rows = []
    directions = view_directions(meshes[0], up)
    for mesh, label in zip(meshes, labels):
        views = [render_mesh(mesh, d, up, size) for d in directions]
        row = np.concatenate(views, axis=1)
        cv2.putText(row, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 2, cv2.LINE_AA)
        rows.append(row)
    picture = np.concatenate(rows, axis=0)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
