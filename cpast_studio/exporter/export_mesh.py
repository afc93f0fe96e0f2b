"""Exports a trained surface model's mesh in the dataset's world frame (COLMAP's), or mapped
from there into another (a LiDAR ground truth's)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal, Optional

import numpy as np
import trimesh

from cpast_studio.evaluation.photo_visibility import seen_by_photos
from cpast_studio.exporter.carried_color import cameras_up, carry_color_to_unseen, surface_slopes
from cpast_studio.exporter.marching_cubes import extract_mesh
from cpast_studio.exporter.mesh_io import save_mesh, transform_mesh, transform_mesh_to_world
from cpast_studio.utils.errors import CpastUserError


SEEN_COLOR = (230, 140, 40, 255)
"""The color-confidence mesh: orange where a color photo sees the surface (the viewer's color photos)."""
UNSEEN_COLOR = (90, 110, 140, 255)
"""... and slate blue where only gray photos do or none: the color there is carried from seen vertices (or extrapolated)."""
UnseenColor = Literal["measured", "field"]
"""Vertex colors where no color photo sees the surface: the hue measured on the seen vertices most
like it, at its luminance (carried_color.py), or the color field's own extrapolation."""
CONFIDENCE_TOLERANCE_CELLS = 2.0
"""How far behind the mesh's own surface, in grid cells, a vertex still counts as on it (marching cubes' error)."""


def export_surface_mesh(
    pipeline, output_path: Path, resolution: int, block_size: int = 128, output_from_world: Optional[np.ndarray] = None,
    color_confidence: bool = False, unseen_color: UnseenColor = "measured",
) -> Path:
    """Marching cubes over the scene sphere, vertex colors from the model, world frame (then
    mapped by `output_from_world` [4, 4] if given); `unseen_color` says where the colors of the
    vertices no training color photo sees come from. With `color_confidence`, each vertex also
    gets `seen_by_color` (1 where a training color photo sees it), and a second mesh
    <name>_color_confidence.ply is colored by it."""
    model = pipeline.model
    functions = model.surface_functions()
    if functions is None:
        raise CpastUserError(f"method {type(model).__name__} has no surface to export")
    sdf_of, rgb_of = functions
    was_training = model.training
    model.eval()
    mesh = extract_mesh(
        sdf_of,
        rgb_of,
        resolution=resolution,
        sphere_radius=model.scene_box.sphere_radius,
        block_size=block_size,
        device=model.device,
    )
    model.train(was_training)
    # with only color photos every photographed surface is measured, and the visibility test would cost a pass per photo
    carry = unseen_color == "measured" and rgb_of is not None and bool(pipeline.datamanager.train_is_gray.any())
    seen = None
    if color_confidence or carry:
        tolerance = CONFIDENCE_TOLERANCE_CELLS * 2 * model.scene_box.sphere_radius / resolution
        seen = seen_by_color_photos(mesh, pipeline.datamanager, tolerance)
    if carry:
        colors = carry_color_to_unseen(mesh.visual.vertex_colors[:, :3] / 255.0, seen == 1, np.asarray(mesh.vertices),
                                       slopes_of(mesh, pipeline.datamanager.train_cameras))
        mesh.visual.vertex_colors = np.round(colors * 255.0).astype(np.uint8)  # [v, 3]
    outputs = pipeline.datamanager.train_dataparser_outputs
    transform = outputs.dataparser_transform.double().numpy()
    mesh = transform_mesh_to_world(mesh, transform, float(outputs.dataparser_scale))
    if output_from_world is not None:
        mesh = transform_mesh(mesh, output_from_world)
    if not color_confidence:
        save_mesh(mesh, output_path)
        return Path(output_path)
    save_mesh(mesh, output_path, {"seen_by_color": seen})
    confidence = trimesh.Trimesh(mesh.vertices, mesh.faces, process=False,
                                 vertex_colors=np.where(seen[:, None] == 1, SEEN_COLOR, UNSEEN_COLOR).astype(np.uint8))
    save_mesh(confidence, confidence_mesh_path(output_path), {"seen_by_color": seen})
    return Path(output_path)


def slopes_of(mesh: trimesh.Trimesh, cameras) -> Optional[np.ndarray]:
    """[v] how far each vertex faces the cameras' up (mesh and cameras in one frame); None without an up."""
    up = cameras_up(cameras.camera_to_worlds.cpu().numpy())
    return None if up is None or len(mesh.vertices) == 0 else surface_slopes(mesh, up)


def confidence_mesh_path(output_path: Path) -> Path:
    output_path = Path(output_path)
    return output_path.with_name(f"{output_path.stem}_color_confidence.ply")


def seen_by_color_photos(mesh: trimesh.Trimesh, datamanager, tolerance: float) -> np.ndarray:
    """[v] uint8: 1 where a training color photo sees the vertex (mesh and cameras in the normalized frame)."""
    color = np.flatnonzero(~datamanager.train_is_gray.cpu().numpy())
    counts = seen_by_photos(np.asarray(mesh.vertices), mesh, datamanager.train_cameras.to("cpu"), color, tolerance)
    return (counts > 0).astype(np.uint8)
