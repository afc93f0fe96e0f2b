"""SIFT features of the photos in the COLMAP database: what SIFT sees of each photo (a gray,
contrast-equalized copy; the workspace keeps the originals), its mask, and the options."""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional

import cv2
import numpy as np

from cpast_dataparser.process_data.photos import Photo, read_gray
from cpast_studio.data.image_io import read_mask, write_image
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.pycolmap_import import pycolmap

CLAHE_TILES = 8
"""Tiles along each side of a photo for CLAHE (OpenCV's default): local enough for a facade in
shade beside one in sun, coarse enough not to amplify the grain of a plain sky."""


def write_sift_photos(photos: List[Photo], folder: Path, clip_limit: float) -> Path:
    """Gray copies of the photos (pixels as stored, as COLMAP reads them) under their own names in
    `folder`, equalized by CLAHE with `clip_limit` (0: none); PNG content whatever the name, which
    COLMAP decodes by its content. Returns `folder`."""
    equalizer = cv2.createCLAHE(clipLimit=clip_limit, tileGridSize=(CLAHE_TILES, CLAHE_TILES)) if clip_limit > 0 else None
    for photo in photos:  # ~0.1 s a photo: no progress bar
        gray = read_gray(photo)  # [H, W]
        if equalizer is not None:
            gray = equalizer.apply(gray)
        target = folder / photo.name
        target.parent.mkdir(parents=True, exist_ok=True)
        cv2.imencode(".png", gray)[1].tofile(str(target))
    return folder


def write_colmap_masks(photos: List[Photo], folder: Path) -> Path:
    """Masks as COLMAP reads them: `<name>.png`, 0 or 255, one for every photo (COLMAP skips a
    photo whose mask is missing once a mask folder is given): all-keep where none was given."""
    for photo in photos:
        width, height = photo.size
        keep = read_mask(photo.mask) if photo.mask is not None else np.ones((height, width), dtype=bool)  # [H, W]
        write_image(folder / f"{photo.name}.png", keep)
    return folder


FIRST_OCTAVE = 0
"""SIFT's first octave at the photo's own resolution (COLMAP: -1, twice upsampled): the upsampled
octave finds the grain of a scan, 3 times the keypoints, matched 10 times slower, into a larger
but wrong model on the textured theater (docs/sfm.md)."""


def extraction_options(max_image_size: int, max_num_features: int) -> pycolmap.FeatureExtractionOptions:
    """COLMAP's SIFT options but the size, the number of features and FIRST_OCTAVE; domain-size
    pooling, which COLMAP suggests for hard sets, gave no more right matches here at 3 times the time."""
    options = pycolmap.FeatureExtractionOptions()
    options.max_image_size = max_image_size
    options.sift.max_num_features = max_num_features
    options.sift.first_octave = FIRST_OCTAVE
    return options


MAX_RATIO = 0.9
"""SIFT's ratio test (COLMAP: 0.8): on a facade of repeated windows and courses the second-nearest
descriptor is often the next window, so 0.8 throws right matches away; at 0.9 the mapper's models
hold 35-37 of the theater's 40 textured photos instead of 11, wrong groups included that
mapping.py's checks take out (docs/sfm.md)."""


def matching_options() -> pycolmap.FeatureMatchingOptions:
    """COLMAP's matching options (cross check included) but the ratio test at MAX_RATIO."""
    options = pycolmap.FeatureMatchingOptions()
    options.sift.max_ratio = MAX_RATIO
    return options


def import_photos(database: Path, photos_folder: Path, photos: List[Photo], camera_model: str, camera_mode) -> None:
    """Cameras and images of the original photos in a new database (their EXIF focal lengths are
    the priors); fails naming a photo COLMAP cannot read."""
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    pycolmap.Database.open(str(database)).close()  # import_images needs the file
    pycolmap.import_images(database, photos_folder, camera_mode=camera_mode, image_names=[photo.name for photo in photos],
                           options=reader)
    _check_all_read(database, photos)


def extract_features(database: Path, sift_folder: Path, photos: List[Photo], masks_folder: Optional[Path],
                     camera_model: str, camera_mode, options: pycolmap.FeatureExtractionOptions) -> None:
    """Features of the photos' copies in sift_folder, for the images import_photos put in the database."""
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = camera_model
    if masks_folder is not None:
        reader.mask_path = str(masks_folder)
    pycolmap.extract_features(database, sift_folder, image_names=[photo.name for photo in photos], camera_mode=camera_mode,
                              reader_options=reader, extraction_options=options, device=pycolmap.Device.cpu)


def _check_all_read(database: Path, photos: List[Photo]) -> None:
    database_handle = pycolmap.Database.open(str(database))
    try:
        read = {image.name for image in database_handle.read_all_images()}
    finally:
        database_handle.close()
    for photo in photos:
        if photo.name not in read:
            raise CpastUserError(f"{photo.path}: COLMAP could not read this photo (damaged file or a format it does not decode).")
