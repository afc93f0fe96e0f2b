"""DataParser for COLMAP datasets: sparse model, photos, masks, dense points, gray flags.

Layout of the data folder (every path configurable):
    images/             photos, named as in the model (COLMAP image names)
    sparse/0 | sparse | dense/sparse   the sparse model (text or binary), first one found
    masks/<name>.png or masks/<stem>.png   optional, 0 = ignore (COLMAP's convention)
    dense/fused.ply + dense/fused.ply.vis  optional dense points and their visibility

Everything is computed once for all images (one normalized frame for train and eval) and
cached; `get_dataparser_outputs(split)` then selects the split's images.

Pixels are not loaded here. Cameras have the resized width/height and keep COLMAP's
distortion; a loader reads each photo as COLMAP did, `read_image(path,
apply_exif_orientation=False)`, resizes it to the camera's size and undistorts it.
"""

from __future__ import annotations

import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional

import numpy as np
import torch

from cpast_dataparser import colmap_model, dataset_files, image_selection
from cpast_dataparser.fused_points import PointVisibility, read_fused_ply, read_visibility
from cpast_dataparser.gray_detection import DETECTION_MAX_SIZE, is_gray_image
from cpast_dataparser.normalization import Normalization, camera_to_worlds_from_cam_from_worlds, compute_normalization
from cpast_dataparser.point_visibility import ObservedPoints, lists_from_observations, positions_by_image_id, positions_by_name
from cpast_studio.cameras.cameras import Cameras
from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_studio.data.dataparsers.base_dataparser import DataParser, DataparserOutputs, MetadataKey, Split
from cpast_studio.data import load_cache
from cpast_studio.data.image_io import read_image, read_mask
from cpast_studio.data.scene_box import SceneBox
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.progress import progress_bar


@dataclass
class _Scene:
    """All registered images (in image_id order) and points, in the normalized frame."""

    names: List[str]
    image_filenames: List[Path]
    mask_filenames: List[Optional[Path]]
    cameras: Cameras  # resized, normalized frame
    is_gray: np.ndarray  # [num_images], bool
    normalization: Normalization
    sparse_points: ObservedPoints  # points3D and their tracks
    dense_points: Optional[ObservedPoints]  # fused.ply and fused.ply.vis; None without fused.ply
    eval_positions: np.ndarray  # [num_eval]


class ColmapDataParser(DataParser):
    """Reads a COLMAP dataset; see the module docstring for the layout."""

    config: ColmapDataParserConfig

    def __init__(self, config: ColmapDataParserConfig):
        super().__init__(config)
        self._scene: Optional[_Scene] = None

    def _generate_dataparser_outputs(self, split: Split) -> DataparserOutputs:
        scene = self._load_scene()
        train_subset = image_selection.train_subset_positions(scene.names, self.config.train_image_names, str(self.config.data))
        selected = image_selection.split_positions(len(scene.names), scene.eval_positions, split, str(self.config.data), train_subset)
        metadata = {
            MetadataKey.IS_GRAY: torch.as_tensor(scene.is_gray[selected]),
            MetadataKey.SPARSE_POINTS: scene.sparse_points.for_images(selected),
        }
        metadata[MetadataKey.DENSE_POINTS_PATH] = Path(self.config.data) / self.config.dense_points_path
        if scene.dense_points is not None:
            metadata[MetadataKey.DENSE_POINTS] = scene.dense_points.for_images(selected)
        return DataparserOutputs(
            image_filenames=[scene.image_filenames[i] for i in selected],
            cameras=scene.cameras[torch.as_tensor(selected)],
            scene_box=SceneBox(aabb=torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]), sphere_radius=1.0),
            mask_filenames=[scene.mask_filenames[i] for i in selected],
            # float64: georeferenced models (coordinates ~1e6, scenes ~1e1) need the precision
            dataparser_transform=torch.as_tensor(scene.normalization.transform, dtype=torch.float64),
            dataparser_scale=float(scene.normalization.scale),
            metadata=metadata,
        )

    def _load_scene(self) -> _Scene:
        if self._scene is None:
            self._scene = self._read_scene()
        return self._scene

    def _read_scene(self) -> _Scene:
        config, data = self.config, Path(self.config.data)
        _check_config(config)
        if not data.is_dir():
            raise CpastUserError(f"{data}: data folder not found.")
        model = colmap_model.read_sparse_model(colmap_model.find_model_folder(data, config.colmap_path))
        if len(model.images) < 2:
            raise CpastUserError(f"{model.path}: only {len(model.images)} registered image(s); at least 2 are needed.")
        names = [image.name for image in model.images]
        image_filenames = _find_images(data / config.images_path, model)
        mask_filenames = _find_masks(data / config.masks_path, model)
        camera_to_worlds = camera_to_worlds_from_cam_from_worlds(np.stack([image.cam_from_world for image in model.images]))
        normalization = self._normalization(model, camera_to_worlds)
        return _Scene(
            names=names,
            image_filenames=image_filenames,
            mask_filenames=mask_filenames,
            cameras=_cameras(model, normalization.poses_to_normalized(camera_to_worlds), config.max_image_size),
            is_gray=self._gray_flags(names, image_filenames, mask_filenames),
            normalization=normalization,
            sparse_points=_sparse_points(model, normalization),
            dense_points=self._dense_points(model, names, normalization),
            eval_positions=image_selection.eval_positions(names, config.eval_image_names, config.eval_every_n, str(data)),
        )

    def _normalization(self, model: colmap_model.SparseModel, camera_to_worlds: np.ndarray) -> Normalization:
        if not np.all(np.isfinite(model.point_positions)):
            raise CpastUserError(f"{model.path}: some 3D points are NaN or infinite.")
        return compute_normalization(
            model.point_positions,
            model.track_lengths,
            camera_to_worlds,
            radius_percentile=self.config.scene_radius_percentile,
            radius_margin=self.config.scene_radius_margin,
            orient_up=self.config.orient_up,
            center_override=self.config.scene_center,
            radius_override=self.config.scene_radius,
            source=str(model.path),
        )

    def _gray_flags(self, names: List[str], image_filenames: List[Path], mask_filenames: List[Optional[Path]]) -> np.ndarray:
        """Detected once per image on a small decode (masked-out pixels do not count), in
        parallel and kept in the load cache, then the user's overrides."""
        cache_path = load_cache.cache_folder(self.config.data) / "gray_flags.json"
        cached = load_cache.read_json(cache_path) if self.config.cache else {}
        keys = [load_cache.cache_key(load_cache.file_stamp(image), load_cache.file_stamp(mask), DETECTION_MAX_SIZE)
                for image, mask in zip(image_filenames, mask_filenames)]

        def detect(index: int) -> bool:
            if keys[index] in cached:
                return bool(cached[keys[index]])
            image = read_image(image_filenames[index], apply_exif_orientation=False, max_size=DETECTION_MAX_SIZE)
            mask_path = mask_filenames[index]
            keep = read_mask(mask_path) if mask_path is not None and image.ndim == 3 else None
            return is_gray_image(image, keep)

        with ThreadPoolExecutor(max_workers=os.cpu_count()) as pool:
            detected = list(progress_bar(pool.map(detect, range(len(names))), "Detecting gray photos", total=len(names), unit="photo"))
        if self.config.cache and any(key not in cached for key in keys):
            load_cache.write_json(cache_path, dict(zip(keys, detected)))
        flags = image_selection.gray_flags_with_overrides(
            detected, names, self.config.gray_image_names, self.config.color_image_names, str(self.config.data)
        )
        return np.array(flags, dtype=bool)

    def _dense_points(self, model: colmap_model.SparseModel, names: List[str], normalization: Normalization):
        """fused.ply points seen by the model's images (matched by name), or None without fused.ply."""
        data = Path(self.config.data)
        ply_path = data / self.config.dense_points_path
        if not ply_path.is_file():
            return None
        vis_path = data / self.config.dense_visibility_path if self.config.dense_visibility_path else Path(f"{ply_path}.vis")
        dense_names = colmap_model.read_registered_image_names(self._dense_model_folder(model))
        points = read_fused_ply(ply_path)
        visibility = self._visibility(vis_path, len(points.positions), dense_names)
        positions = normalization.points_to_normalized(points.positions).astype(np.float32)  # [num_points, 3]
        return ObservedPoints(positions, points.colors, visibility.offsets, visibility.point_indices, positions_by_name(names, dense_names))

    def _visibility(self, vis_path: Path, num_points: int, dense_names: List[str]) -> PointVisibility:
        """read_visibility, or its lists from the load cache when the file and the dense model's
        images are the same."""
        cap = self.config.dense_max_points_per_image
        if not self.config.cache or not vis_path.is_file():
            return read_visibility(vis_path, num_points, len(dense_names), cap)
        key = load_cache.cache_key(load_cache.file_stamp(vis_path), num_points, dense_names, cap)
        folder = load_cache.cache_folder(self.config.data)
        offsets, point_indices = (load_cache.read_array(folder / f"vis_{key}_{part}.npy") for part in ("offsets", "points"))
        if offsets is not None and point_indices is not None and len(offsets) == len(dense_names) + 1 and offsets[-1] == len(point_indices):
            return PointVisibility(num_points, offsets, point_indices)
        visibility = read_visibility(vis_path, num_points, len(dense_names), cap)
        load_cache.write_array(folder / f"vis_{key}_offsets.npy", visibility.offsets)
        load_cache.write_array(folder / f"vis_{key}_points.npy", visibility.point_indices)
        return visibility

    def _dense_model_folder(self, model: colmap_model.SparseModel) -> Path:
        data = Path(self.config.data)
        if self.config.dense_model_path is not None:
            return colmap_model.find_model_folder(data, self.config.dense_model_path)
        default = data / "dense" / "sparse"
        return default if colmap_model.is_model_folder(default) else model.path


def _check_config(config: ColmapDataParserConfig) -> None:
    if config.max_image_size < 0:
        raise CpastUserError(f"{config.data}: max_image_size must be positive (0: full size), got {config.max_image_size}.")
    if not 0.0 < config.scene_radius_percentile <= 1.0:
        raise CpastUserError(f"{config.data}: scene_radius_percentile must be in (0, 1], got {config.scene_radius_percentile}.")
    if config.scene_radius_margin <= 0.0:
        raise CpastUserError(f"{config.data}: scene_radius_margin must be positive, got {config.scene_radius_margin}.")
    if config.scene_radius is not None and not config.scene_radius > 0.0:
        raise CpastUserError(f"{config.data}: scene_radius must be positive, got {config.scene_radius}.")


def _find_images(images_folder: Path, model: colmap_model.SparseModel) -> List[Path]:
    """Each model image's photo; it must exist and have its camera's aspect ratio."""
    paths = [dataset_files.image_file(images_folder, image.name) for image in model.images]
    for image, path in zip(model.images, paths):
        dataset_files.check_size_matches_camera(path, (image.intrinsics.width, image.intrinsics.height))
    return paths


def _find_masks(masks_folder: Path, model: colmap_model.SparseModel) -> List[Optional[Path]]:
    """Each model image's mask or None; a mask must have its camera's aspect ratio."""
    masks = [dataset_files.mask_file(masks_folder, image.name) for image in model.images]
    for image, mask in zip(model.images, masks):
        if mask is not None:
            dataset_files.check_size_matches_camera(mask, (image.intrinsics.width, image.intrinsics.height), what="mask")
    unused = dataset_files.unused_masks(masks_folder, [mask for mask in masks if mask is not None])
    if unused:
        print(f"warning: {masks_folder}: {len(unused)} mask(s) for no image of the COLMAP model, ignored "
              f"(e.g. {unused[0].name})", file=sys.stderr)
    return masks


def _sparse_points(model: colmap_model.SparseModel, normalization: Normalization) -> ObservedPoints:
    """points3D in the normalized frame, with their track observations mapped to image positions."""
    image_positions = positions_by_image_id(model.observation_image_ids, [image.image_id for image in model.images])
    offsets, point_indices = lists_from_observations(model.observation_points, image_positions, len(model.images))
    positions = normalization.points_to_normalized(model.point_positions).astype(np.float32)  # [num_points, 3]
    return ObservedPoints(positions, model.point_colors, offsets, point_indices, np.arange(len(model.images)))


def _cameras(model: colmap_model.SparseModel, camera_to_worlds: np.ndarray, max_image_size: int) -> Cameras:
    """Cameras of all images (normalized poses [n, 3, 4]), shrunk to max_image_size."""
    intrinsics = [image.intrinsics for image in model.images]

    def column(name: str) -> torch.Tensor:
        return torch.tensor([getattr(i, name) for i in intrinsics], dtype=torch.float32)

    cameras = Cameras(
        camera_to_worlds=torch.as_tensor(camera_to_worlds, dtype=torch.float32),
        fx=column("fx"),
        fy=column("fy"),
        cx=column("cx"),
        cy=column("cy"),
        width=torch.tensor([i.width for i in intrinsics], dtype=torch.long),
        height=torch.tensor([i.height for i in intrinsics], dtype=torch.long),
        distortion_params=torch.tensor([i.distortion for i in intrinsics], dtype=torch.float32),
    )
    longest_side = torch.maximum(cameras.width, cameras.height).double()
    factors = torch.ones_like(longest_side) if max_image_size == 0 else torch.clamp(max_image_size / longest_side, max=1.0)
    return cameras.rescaled(factors)
