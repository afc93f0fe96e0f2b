"""Structure from motion with pycolmap on the CPU: SIFT features (masks honored), exhaustive
matching, incremental mapping; the largest reconstruction is kept."""

from __future__ import annotations

import sys
from contextlib import contextmanager
from pathlib import Path
from typing import Dict, List

import numpy as np

from cpast_dataparser.process_data.photos import Photo
from cpast_studio.utils.pycolmap_import import pycolmap
from cpast_studio.data.image_io import read_mask, write_image
from cpast_studio.utils.errors import CpastUserError

CAMERA_MODES = {"per-image": pycolmap.CameraMode.PER_IMAGE, "per-folder": pycolmap.CameraMode.PER_FOLDER, "single": pycolmap.CameraMode.SINGLE}
MIN_REGISTERED_PHOTOS = 2
"""Fewer posed photos is no model; more would discard the small models archival sets can give."""
RANDOM_SEED = 0
"""Fixed, so that the same photos give the same model."""


def reconstruct(photos_folder: Path, photos: List[Photo], work_dir: Path, camera_model: str, camera_mode: str,
                max_image_size: int, max_num_features: int, verbose: bool):
    """The largest pycolmap.Reconstruction of the photos; the database is work_dir/database.db."""
    database = work_dir / "database.db"
    pycolmap.set_random_seed(RANDOM_SEED)
    with _colmap_log(verbose):
        num_masked = sum(photo.mask is not None for photo in photos)
        print(f"[1/3] SIFT features of {len(photos)} photos ({num_masked} with masks), at most {max_image_size} px wide or high")
        _extract_features(database, photos_folder, photos, work_dir, camera_model, CAMERA_MODES[camera_mode],
                          max_image_size, max_num_features)
        print("[2/3] matching every pair of photos")
        pycolmap.match_exhaustive(database, device=pycolmap.Device.cpu)
        print("[3/3] incremental mapping")
        reconstructions = pycolmap.incremental_mapping(database, photos_folder, work_dir / "models", _mapping_options())
    return _largest(reconstructions, photos, photos_folder)


@contextmanager
def _colmap_log(verbose: bool):
    """COLMAP's own log only with --verbose (it writes several lines per photo)."""
    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = previous if verbose else int(pycolmap.logging.FATAL)
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = previous


def _extract_features(database: Path, photos_folder: Path, photos: List[Photo], work_dir: Path, camera_model: str,
                      camera_mode, max_image_size: int, max_num_features: int) -> None:
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    if any(photo.mask is not None for photo in photos):
        reader.mask_path = str(_colmap_masks(photos, work_dir / "masks"))
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.max_image_size = max_image_size
    extraction.sift.max_num_features = max_num_features
    pycolmap.extract_features(database, photos_folder, image_names=[photo.name for photo in photos],
                              camera_mode=camera_mode, reader_options=reader, extraction_options=extraction,
                              device=pycolmap.Device.cpu)
    _check_all_read(database, photos)


def _colmap_masks(photos: List[Photo], folder: Path) -> Path:
    """Masks as COLMAP reads them: `<name>.png`, 0 or 255, one for every photo (COLMAP skips a
    photo whose mask is missing once a mask folder is given): all-keep where none was given."""
    for photo in photos:
        width, height = photo.size
        keep = read_mask(photo.mask) if photo.mask is not None else np.ones((height, width), dtype=bool)  # [H, W]
        write_image(folder / f"{photo.name}.png", keep)
    return folder


def _check_all_read(database: Path, photos: List[Photo]) -> None:
    database_handle = pycolmap.Database.open(str(database))
    try:
        read = {image.name for image in database_handle.read_all_images()}
    finally:
        database_handle.close()
    for photo in photos:
        if photo.name not in read:
            raise CpastUserError(f"{photo.path}: COLMAP could not read this photo (damaged file or a format it does not decode).")


def _mapping_options():
    options = pycolmap.IncrementalPipelineOptions()
    options.min_model_size = MIN_REGISTERED_PHOTOS  # small archival sets: keep a model of a few photos
    options.random_seed = RANDOM_SEED
    return options


def _largest(reconstructions: Dict[int, object], photos: List[Photo], photos_folder: Path):
    """The reconstruction with the most registered photos; a warning names the photos left out."""
    largest = max(reconstructions.values(), key=lambda reconstruction: reconstruction.num_reg_images(), default=None)
    if largest is None or largest.num_reg_images() < MIN_REGISTERED_PHOTOS:
        raise CpastUserError(
            f"{photos_folder}: COLMAP could not pose any two of the {len(photos)} photos (too few features matched "
            "between them); it needs photos of the same building from overlapping viewpoints."
        )
    registered = {largest.images[image_id].name for image_id in largest.reg_image_ids()}
    left_out = [photo.name for photo in photos if photo.name not in registered]
    if left_out:
        models = f" ({len(reconstructions)} separate models; the largest is kept)" if len(reconstructions) > 1 else ""
        print(f"warning: {len(left_out)} of {len(photos)} photos could not be posed and are left out of the model{models}: "
              f"{', '.join(left_out[:10])}{', ...' if len(left_out) > 10 else ''}", file=sys.stderr)
    print(f"posed {len(registered)} of {len(photos)} photos, {largest.num_points3D()} sparse points, "
          f"mean reprojection error {largest.compute_mean_reprojection_error():.2f} px")
    return largest
