"""The color photos of a workspace, and which surface points they see (world frame).

The workspace is read by a registered dataparser (the one the mesh was trained with), so the gray
flags, cameras and frame are those training used.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import trimesh

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.data.dataparsers.base_dataparser import DataparserOutputs, MetadataKey
from cpast_studio.evaluation.photo_visibility import seen_by_photos
from cpast_studio.exporter.mesh_io import transform_mesh
from cpast_studio.utils.errors import CpastUserError


@dataclass
class ColorPhotos:
    cameras: Cameras  # all training photos, normalized frame, pinhole (photos are undistorted when loaded)
    color_indices: np.ndarray  # [k] int: the photos that carry color
    normalized_from_world: np.ndarray  # [3, 4]: normalized = A world + b, the scale included
    scale: float  # normalized units per world unit

    @classmethod
    def of(cls, outputs: DataparserOutputs, is_gray) -> "ColorPhotos":
        matrix = outputs.dataparser_scale * outputs.dataparser_transform.double().numpy()  # [3, 4]
        color = np.flatnonzero(~np.asarray(is_gray, dtype=bool))
        return cls(outputs.cameras.without_distortion(), color, matrix, float(outputs.dataparser_scale))

    def seen_by(self, points: np.ndarray, surface: trimesh.Trimesh, tolerance: float) -> np.ndarray:
        """[n] int: how many color photos see each world point [n, 3], `surface` (world frame)
        hiding what lies behind it; `tolerance` in world units."""
        normalized = points @ self.normalized_from_world[:, :3].T + self.normalized_from_world[:, 3]
        occluder = transform_mesh(surface, self.normalized_from_world)
        return seen_by_photos(normalized, occluder, self.cameras, self.color_indices, tolerance * self.scale)


def read_color_photos(workspace: Path, dataparser_name: str) -> ColorPhotos:
    """The training photos of `workspace` as dataparser `dataparser_name` reads them."""
    from cpast_studio.plugins.registry import discover_dataparsers

    dataparsers = discover_dataparsers()
    if dataparser_name not in dataparsers:
        raise CpastUserError(f"no dataparser {dataparser_name!r} is installed (installed: {', '.join(dataparsers) or 'none'})")
    config = replace(copy.deepcopy(dataparsers[dataparser_name].config), data=Path(workspace))
    return _training_color_photos(config, f"{workspace}: dataparser {dataparser_name!r}")


def read_run_color_photos(config_path: Path) -> ColorPhotos:
    """The training photos of a run (its config.yml) as its own dataparser read them: its subset, its gray flags."""
    from cpast_studio.utils.config_io import load_config

    return _training_color_photos(load_config(config_path).pipeline.datamanager.dataparser, f"{config_path}: the dataparser")


def _training_color_photos(dataparser_config, source: str) -> ColorPhotos:
    outputs = dataparser_config.setup().get_dataparser_outputs("train")
    is_gray = outputs.metadata.get(MetadataKey.IS_GRAY)
    if is_gray is None:
        raise CpastUserError(f"{source} says nothing of which photos are gray")
    return ColorPhotos.of(outputs, is_gray)
