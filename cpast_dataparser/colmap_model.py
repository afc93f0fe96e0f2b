"""Finding a COLMAP sparse model on disk and reading it with pycolmap (text or binary)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Sequence

import numpy as np

from cpast_dataparser.camera_models import Intrinsics, intrinsics_from_colmap
from cpast_studio.utils.errors import CpastUserError

MODEL_SEARCH_PATHS = ("sparse/0", "sparse", "dense/sparse")
"""Where `ns-process-data` / `colmap mapper` (sparse/0, sparse) and `colmap image_undistorter`
(dense/sparse) put models, relative to the data folder; the first one found is used."""

PHOTO_SUFFIXES = {".jpg", ".jpeg", ".png", ".tif", ".tiff", ".bmp", ".webp"}


@dataclass
class RegisteredImage:
    """An image with a pose in the model."""

    image_id: int
    name: str  # path relative to the images folder, as COLMAP stores it
    intrinsics: Intrinsics
    cam_from_world: np.ndarray  # [3, 4], float64: x_camera = R @ x_world + t


@dataclass
class SparseModel:
    """Registered images (by image_id) and the points3D with their tracks."""

    path: Path
    images: List[RegisteredImage]
    point_positions: np.ndarray  # [num_points, 3], float64, COLMAP world frame
    point_colors: np.ndarray  # [num_points, 3], uint8
    observation_points: np.ndarray  # [num_observations], int64: index into the points
    observation_image_ids: np.ndarray  # [num_observations], int64: COLMAP image_id

    @property
    def track_lengths(self) -> np.ndarray:  # [num_points]
        return np.bincount(self.observation_points, minlength=len(self.point_positions))


def is_model_folder(path: Path) -> bool:
    return any((path / f"cameras{ext}").is_file() and (path / f"images{ext}").is_file() for ext in (".bin", ".txt"))


def find_model_folder(data: Path, override: Optional[Path]) -> Path:
    """The sparse model folder: `override` (relative to `data` or absolute), else the first of
    MODEL_SEARCH_PATHS that holds a model."""
    if override is not None:
        path = data / override
        if not is_model_folder(path):
            raise CpastUserError(f"{path}: no COLMAP model here (cameras and images .bin or .txt files).")
        return path
    for relative in MODEL_SEARCH_PATHS:
        if is_model_folder(data / relative):
            return data / relative
    looked_in = ", ".join(str(data / relative) for relative in MODEL_SEARCH_PATHS)
    hint = ""
    if _has_photos(data / "images"):
        hint = f" Photos found in {data / 'images'}: run `ns-process-data images --data {data} --output-dir {data}` to compute camera poses."
    elif _has_photos(data):
        hint = (f" Photos found in {data}: run `ns-process-data images --data {data} --output-dir {data}-workspace` to compute "
                f"camera poses, then train with --data {data}-workspace.")
    raise CpastUserError(f"{data}: no COLMAP sparse model found (looked in {looked_in}).{hint}")


def read_sparse_model(path: Path) -> SparseModel:
    """Registered images with intrinsics and poses, and points3D with tracks."""
    reconstruction = _load_reconstruction(path)
    images = [_registered_image(reconstruction, image_id, path) for image_id in sorted(reconstruction.reg_image_ids())]
    positions, colors, observation_points, observation_image_ids = _points_and_tracks(reconstruction)
    return SparseModel(path, images, positions, colors, observation_points, observation_image_ids)


def read_registered_image_names(path: Path) -> List[str]:
    """Names of the registered images in image_id order (how fused.ply.vis indexes images)."""
    reconstruction = _load_reconstruction(path)
    return [reconstruction.images[image_id].name for image_id in sorted(reconstruction.reg_image_ids())]


def _load_reconstruction(path: Path):
    from cpast_studio.utils.pycolmap_import import pycolmap  # lazily: --help stays fast

    try:
        return pycolmap.Reconstruction(str(path))
    except Exception as error:  # noqa: BLE001 - pycolmap raises ValueError/RuntimeError on bad files
        message = str(error).strip().splitlines()[-1] if str(error).strip() else type(error).__name__
        raise CpastUserError(f"{path}: could not read the COLMAP model ({message}).") from error


def _registered_image(reconstruction, image_id: int, path: Path) -> RegisteredImage:
    image = reconstruction.images[image_id]
    camera = reconstruction.cameras[image.camera_id]
    intrinsics = intrinsics_from_colmap(camera.model_name, camera.width, camera.height, camera.params, path)
    cam_from_world = np.asarray(image.cam_from_world().matrix(), dtype=np.float64)  # [3, 4]
    if not np.all(np.isfinite(cam_from_world)):
        raise CpastUserError(f"{path}: image {image.name} has a non-finite pose.")
    return RegisteredImage(int(image_id), image.name, intrinsics, cam_from_world)


def _points_and_tracks(reconstruction):
    """positions [P, 3], colors [P, 3], and per observation (point index, image_id) [M]; points
    in point3D_id order (deterministic, the same for text and binary models)."""
    points3D = reconstruction.points3D
    points = [points3D[point_id] for point_id in sorted(points3D.keys())]
    positions = np.array([point.xyz for point in points], dtype=np.float64).reshape(-1, 3)
    colors = np.array([point.color for point in points], dtype=np.uint8).reshape(-1, 3)
    track_image_ids: List[Sequence[int]] = [[element.image_id for element in point.track.elements] for point in points]
    lengths = np.array([len(ids) for ids in track_image_ids], dtype=np.int64)
    observation_points = np.repeat(np.arange(len(points), dtype=np.int64), lengths)
    observation_image_ids = np.fromiter((i for ids in track_image_ids for i in ids), dtype=np.int64, count=int(lengths.sum()))
    return positions, colors, observation_points, observation_image_ids


def _has_photos(folder: Path) -> bool:
    return folder.is_dir() and any(path.suffix.lower() in PHOTO_SUFFIXES for path in folder.iterdir())
