"""Exports a trained surface model's mesh in the dataset's world frame (COLMAP's), or mapped
from there into another (a LiDAR ground truth's)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

import numpy as np

from cpast_studio.exporter.marching_cubes import extract_mesh
from cpast_studio.exporter.mesh_io import save_mesh, transform_mesh, transform_mesh_to_world
from cpast_studio.utils.errors import CpastUserError


def export_surface_mesh(
    pipeline, output_path: Path, resolution: int, block_size: int = 128, output_from_world: Optional[np.ndarray] = None
) -> Path:
    """Marching cubes over the scene sphere, vertex colors from the model, world frame (then
    mapped by `output_from_world` [4, 4] if given)."""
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
    outputs = pipeline.datamanager.train_dataparser_outputs
    transform = outputs.dataparser_transform.double().numpy()
    mesh = transform_mesh_to_world(mesh, transform, float(outputs.dataparser_scale))
    if output_from_world is not None:
        mesh = transform_mesh(mesh, output_from_world)
    save_mesh(mesh, output_path)
    return Path(output_path)
