"""The panel's mesh: marching cubes of the current model between training steps, shown in the
scene (normalized frame) with its vertex colors."""

from __future__ import annotations

from typing import Callable, Optional

import trimesh
from torch import Tensor

from cpast_studio.exporter.marching_cubes import extract_mesh
from cpast_studio.viewer.model_lock import ModelLock, inference_mode


class MeshCancelled(Exception):
    """The viewer stopped during an extraction."""


def extract_preview_mesh(
    model, lock: ModelLock, resolution: int, batch_points: int, progress: Callable[[float], None] = lambda fraction: None,
    cancelled: Callable[[], bool] = lambda: False,
) -> Optional[trimesh.Trimesh]:
    """The model's colored surface in the normalized frame (None for a model without one),
    `batch_points` SDF or color queries at a time between training steps; `progress` gets the
    fraction of the grid done; MeshCancelled as soon as `cancelled()`."""
    functions = model.surface_functions()
    if functions is None:
        return None
    total_points = (resolution + 1) ** 3
    done = [0]

    def between_steps(function: Callable[[Tensor], Tensor], counted: bool) -> Callable[[Tensor], Tensor]:
        def call(positions: Tensor) -> Tensor:  # [n, 3] -> [n, ...]
            if cancelled():
                raise MeshCancelled()
            with inference_mode(model, lock):
                values = function(positions)
            if counted:
                done[0] += len(positions)
                progress(min(1.0, done[0] / total_points))
            return values

        return call

    sdf_of, rgb_of = functions
    return extract_mesh(
        between_steps(sdf_of, counted=True), between_steps(rgb_of, counted=False), resolution=resolution,
        sphere_radius=model.scene_box.sphere_radius, batch_size=batch_points, device=model.device, progress=False,
    )
