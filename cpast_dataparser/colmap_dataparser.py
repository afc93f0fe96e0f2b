"""DataParser for COLMAP datasets: sparse model, photos, masks, dense points, gray flags.

Layout of the data folder (every path configurable):
    images/             photos, named as in the model (COLMAP image names)
    sparse/0 | sparse | dense/sparse   the sparse model (text or binary), first one found
    masks/<name>.png or masks/<stem>.png   optional, 0 = ignore (COLMAP's convention)
    dense/fused.ply + dense/fused.ply.vis  optional dense points and their visibility

or a Heritage-Recon scene (heritage_recon.py): photos in dense/images, the model in dense/sparse,
the split in <scene>.tsv (images it does not list are left out), the scene sphere in config.yaml,
masks from the ADE20K labels of semantic_maps/.

The training images can then be narrowed to the paper's regimes: `train_subset` of them, and
`gray_fraction` of their color photos read as luminance only.

Everything is computed once for all images (one normalized frame for train and eval) and
cached; `get_dataparser_outputs(split)` then selects the split's images.

Pixels are not loaded here. Cameras have the resized width/height and keep COLMAP's
distortion; a loader reads each photo as COLMAP did, `read_image(path,
apply_exif_orientation=False)`, resizes it to the camera's size and undistorts it.
"""

from __future__ import annotations

import dataclasses
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import List, Optional, Tuple

import numpy as np
import torch

from cpast_dataparser import ade20k, colmap_model, dataset_files, heritage_recon, image_selection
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
    train_positions: np.ndarray  # [num_train]
    ignored_labels: Tuple[int, ...]  # masked labels of label-map masks
    selection: dict  # which images train, evaluate, count as gray (dataparser_images.json)


class ColmapDataParser(DataParser):
    """Reads a COLMAP dataset; see the module docstring for the layout."""

    config: ColmapDataParserConfig

    def __init__(self, config: ColmapDataParserConfig):
        super().__init__(config)
        self._scene: Optional[_Scene] = None

    def _generate_dataparser_outputs(self, split: Split) -> DataparserOutputs:
        scene = self._load_scene()
        selected = image_selection.split_positions(len(scene.names), scene.eval_positions, split, str(self.config.data), scene.train_positions)
        metadata = {
            MetadataKey.IS_GRAY: torch.as_tensor(scene.is_gray[selected]),
            MetadataKey.SPARSE_POINTS: scene.sparse_points.for_images(selected),
            MetadataKey.IMAGE_SELECTION: scene.selection,
        }
        metadata[MetadataKey.DENSE_POINTS_PATH] = Path(self.config.data) / self.config.dense_points_path
        if scene.dense_points is not None:
            metadata[MetadataKey.DENSE_POINTS] = scene.dense_points.for_images(selected)
        return DataparserOutputs(
            image_filenames=[scene.image_filenames[i] for i in selected],
            cameras=scene.cameras[torch.as_tensor(selected)],
            scene_box=SceneBox(aabb=torch.tensor([[-1.0, -1.0, -1.0], [1.0, 1.0, 1.0]]), sphere_radius=1.0),
            mask_filenames=[scene.mask_filenames[i] for i in selected],
            mask_ignored_labels=scene.ignored_labels,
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
        heritage = self._heritage_recon_files(data)
        model = colmap_model.read_sparse_model(colmap_model.find_model_folder(data, config.colmap_path))
        left_out: List[str] = []
        if heritage is not None:
            kept = heritage_recon.kept_and_left_out([image.name for image in model.images], heritage.splits, heritage.tsv_path)
            left_out = [image.name for image, keep in zip(model.images, kept) if not keep]
            model = dataclasses.replace(model, images=[image for image, keep in zip(model.images, kept) if keep])
        if len(model.images) < 2:
            raise CpastUserError(f"{model.path}: only {len(model.images)} registered image(s); at least 2 are needed.")
        names = [image.name for image in model.images]
        image_filenames = _find_images(data / (config.images_path or (heritage_recon.IMAGES if heritage else Path("images"))), model)
        ignored_labels = tuple(ade20k.label_ids(config.mask_labels, str(data))) if heritage else ()
        mask_filenames = _find_masks(data / config.masks_path, model) if heritage is None else _find_semantic_maps(data, model, ignored_labels)
        camera_to_worlds = camera_to_worlds_from_cam_from_worlds(np.stack([image.cam_from_world for image in model.images]))
        normalization = self._normalization(model, camera_to_worlds, None if heritage is None else heritage.scene_config)
        eval_names = config.eval_image_names or ([n for n in names if heritage.splits[n] == "test"] if heritage else [])
        eval_positions = image_selection.eval_positions(names, eval_names, config.eval_every_n, str(data))
        is_gray = self._gray_flags(names, image_filenames, mask_filenames, ignored_labels)
        train_positions, turned = self._training_positions(names, eval_positions, is_gray)
        is_gray[turned] = True
        selection = {
            "layout": "heritage-recon" if heritage else "colmap", **_names(names, train=train_positions, eval=eval_positions,
                                                                           gray=train_positions[is_gray[train_positions]], turned_gray=turned),
            "left_out": left_out, "train_subset": config.train_subset, "gray_fraction": config.gray_fraction,
            "selection_seed": config.selection_seed,
        }
        print(_describe(data, selection))
        return _Scene(
            names=names,
            image_filenames=image_filenames,
            mask_filenames=mask_filenames,
            cameras=_cameras(model, normalization.poses_to_normalized(camera_to_worlds), config.max_image_size),
            is_gray=is_gray,
            normalization=normalization,
            sparse_points=_sparse_points(model, normalization),
            dense_points=self._dense_points(model, names, normalization),
            eval_positions=eval_positions,
            train_positions=train_positions,
            ignored_labels=ignored_labels,
            selection=selection,
        )

    def _heritage_recon_files(self, data: Path) -> Optional[heritage_recon.HeritageReconFiles]:
        layout = self.config.layout
        if layout == "heritage-recon" or (layout == "auto" and heritage_recon.is_heritage_recon(data)):
            return heritage_recon.read_heritage_recon_files(data)
        return None

    def _training_positions(self, names: List[str], eval_positions: np.ndarray, is_gray: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Positions of the training images (train_image_names, then train_subset of them) and of
        the color ones among them that gray_fraction turns gray."""
        config, source = self.config, str(self.config.data)
        named = image_selection.train_subset_positions(names, config.train_image_names, source)
        train = image_selection.split_positions(len(names), eval_positions, "train", source, named)
        subset_rng, gray_rng = np.random.default_rng(config.selection_seed).spawn(2)
        if config.train_subset > 0:
            train = image_selection.subset_of_train(train, is_gray, config.train_subset, subset_rng, source)
        turned = image_selection.turned_gray(train, is_gray, config.gray_fraction, gray_rng)
        return train, turned

    def _normalization(self, model: colmap_model.SparseModel, camera_to_worlds: np.ndarray, scene_config) -> Normalization:
        if not np.all(np.isfinite(model.point_positions)):
            raise CpastUserError(f"{model.path}: some 3D points are NaN or infinite.")
        center, radius = self.config.scene_center, self.config.scene_radius
        if scene_config is not None:  # NeuralRecon-W's scene sphere, unless set by hand
            center = center if center is not None else scene_config.origin
            radius = radius if radius is not None else scene_config.radius
        return compute_normalization(
            model.point_positions,
            model.track_lengths,
            camera_to_worlds,
            radius_percentile=self.config.scene_radius_percentile,
            radius_margin=self.config.scene_radius_margin,
            orient_up=self.config.orient_up,
            center_override=center,
            radius_override=radius,
            source=str(model.path),
        )

    def _gray_flags(
        self, names: List[str], image_filenames: List[Path], mask_filenames: List[Optional[Path]], ignored_labels: Tuple[int, ...]
    ) -> np.ndarray:
        """Detected once per image on a small decode (masked-out pixels do not count), in
        parallel and kept in the load cache, then the user's overrides."""
        cache_path = load_cache.cache_folder(self.config.data) / "gray_flags.json"
        cached = load_cache.read_json(cache_path) if self.config.cache else {}
        keys = [load_cache.cache_key(load_cache.file_stamp(image), load_cache.file_stamp(mask), DETECTION_MAX_SIZE, ignored_labels)
                for image, mask in zip(image_filenames, mask_filenames)]

        def detect(index: int) -> bool:
            if keys[index] in cached:
                return bool(cached[keys[index]])
            image = read_image(image_filenames[index], apply_exif_orientation=False, max_size=DETECTION_MAX_SIZE)
            mask_path = mask_filenames[index]
            keep = read_mask(mask_path, ignored_labels=ignored_labels) if mask_path is not None and image.ndim == 3 else None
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
        path = load_cache.cache_folder(self.config.data) / f"vis_{load_cache.cache_key(str(vis_path.resolve()), cap)}.npz"
        stored = load_cache.read_entry(path, key)
        if stored is not None and len(stored["offsets"]) == len(dense_names) + 1 and stored["offsets"][-1] == len(stored["point_indices"]):
            return PointVisibility(num_points, stored["offsets"], stored["point_indices"])
        visibility = read_visibility(vis_path, num_points, len(dense_names), cap)
        load_cache.write_entry(path, key, offsets=visibility.offsets, point_indices=visibility.point_indices)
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
    if config.train_subset < 0:
        raise CpastUserError(f"{config.data}: train_subset must be >= 0 (0: every training image), got {config.train_subset}.")
    if not 0.0 <= config.gray_fraction <= 1.0:
        raise CpastUserError(f"{config.data}: gray_fraction must be in [0, 1], got {config.gray_fraction}.")


def _names(names: List[str], **positions: np.ndarray) -> dict:
    """{key: the names at those positions} for the selection record."""
    return {key: [names[i] for i in value] for key, value in positions.items()}


def _describe(data: Path, selection: dict) -> str:
    """One line on what trains: the split, what the tsv left out, the regimes."""
    line = f"{data}: {selection['layout']} layout, {len(selection['train'])} training and {len(selection['eval'])} eval images"
    if selection["left_out"]:
        line += f", {len(selection['left_out'])} left out (not in the tsv)"
    if selection["train_subset"]:
        line += f"; train_subset {selection['train_subset']} (seed {selection['selection_seed']})"
    line += f"; {len(selection['gray'])} of the training images read as gray"
    if selection["turned_gray"]:
        line += f" ({len(selection['turned_gray'])} color ones turned gray by gray_fraction {selection['gray_fraction']})"
    return line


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


def _find_semantic_maps(data: Path, model: colmap_model.SparseModel, ignored_labels: Tuple[int, ...]) -> List[Optional[Path]]:
    """Each image's semantic map or None (all None when no label is masked); a map must have its
    camera's aspect ratio."""
    if not ignored_labels:
        return [None] * len(model.images)
    maps = heritage_recon.semantic_map_files(data, [image.name for image in model.images])
    for image, path in zip(model.images, maps):
        if path is not None:
            dataset_files.check_size_matches_camera(path, (image.intrinsics.width, image.intrinsics.height), what="semantic map")
    return maps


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
