"""Structure from motion with pycolmap on the CPU (docs/sfm.md): SIFT on contrast-equalized gray
copies of the photos (masks honored), exhaustive matching, incremental mapping; the largest
model is kept, without the photos its verified matches contradict, its tracks completed by
patch matching."""

from __future__ import annotations

from contextlib import contextmanager
from pathlib import Path
from typing import List

from cpast_dataparser.process_data import features, mapping
from cpast_dataparser.process_data.photos import Photo
from cpast_studio.utils.pycolmap_import import pycolmap

CAMERA_MODES = {"per-image": pycolmap.CameraMode.PER_IMAGE, "per-folder": pycolmap.CameraMode.PER_FOLDER, "single": pycolmap.CameraMode.SINGLE}
CLAHE_CLIP_LIMIT = 2.0
"""CLAHE's contrast limit for the copies SIFT sees: more keypoints on faded, low-contrast scans
without amplifying grain into features (docs/sfm.md)."""


def reconstruct(photos_folder: Path, photos: List[Photo], work_dir: Path, camera_model: str, camera_mode: str,
                max_image_size: int, max_num_features: int, verbose: bool):
    """The largest checked pycolmap.Reconstruction of the photos; the database is work_dir/database.db."""
    database = work_dir / "database.db"
    pycolmap.set_random_seed(mapping.RANDOM_SEED)
    with colmap_log(verbose):
        num_masked = sum(photo.mask is not None for photo in photos)
        print(f"[1/3] SIFT features of {len(photos)} photos ({num_masked} with masks), at most {max_image_size} px wide or high")
        features.import_photos(database, photos_folder, photos, camera_model, CAMERA_MODES[camera_mode])
        sift_folder = features.write_sift_photos(photos, work_dir / "sift", CLAHE_CLIP_LIMIT)
        masks_folder = features.write_colmap_masks(photos, work_dir / "masks") if num_masked else None
        features.extract_features(database, sift_folder, photos, masks_folder, camera_model, CAMERA_MODES[camera_mode],
                                  features.extraction_options(max_image_size, max_num_features))
        print("[2/3] matching every pair of photos")
        pycolmap.match_exhaustive(database, matching_options=features.matching_options(), device=pycolmap.Device.cpu)
        print("[3/3] incremental mapping")
        model = mapping.map_photos(database, photos_folder, work_dir, photos)
    mapping.report(model, photos, photos_folder)
    return model


@contextmanager
def colmap_log(verbose: bool):
    """COLMAP's own log only with --verbose (it writes several lines per photo)."""
    previous = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = previous if verbose else int(pycolmap.logging.FATAL)
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = previous
