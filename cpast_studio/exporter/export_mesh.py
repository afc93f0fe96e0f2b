"""Exports a trained surface model's mesh in the dataset's world frame (COLMAP's)."""

from __future__ import annotations

from pathlib import Path


from cpast_studio.exporter.marching_cubes import extract_mesh, save_mesh, transform_mesh_to_world
from cpast_studio.utils.errors import CpastUserError


def export_surface_mesh(pipeline, output_path: Path, resolution: int, block_size: int = 128) -> Path:
    """Marching cubes over the scene sphere, vertex colors from the model, world frame."""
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
    save_mesh(mesh, output_path)
    return Path(output_path)
