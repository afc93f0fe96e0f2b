"""Reading and writing photos and masks: any path (non-ASCII, spaces), any common file mode.

`read_image` returns uint8 [H, W] for single-channel files (gray, gray + alpha, 16-bit gray) and
uint8 [H, W, 3] RGB for everything else (RGB, RGBA, palette, CMYK, 16-bit color).

Masks are 8-bit images (0 = ignore, COLMAP's convention) or label maps: `.npz` files whose
`arr_0` holds one class id per pixel (semantic segmentation, as NeuralRecon-W's
prepare_semantic_maps.py writes ADE20K labels), where the pixels of the ignored labels are masked.

EXIF orientation: `read_image(path)` applies it (the photo as a viewer shows it). COLMAP does
NOT: its poses and camera sizes refer to the pixels as stored in the file, so code that pairs
pixels with COLMAP cameras must call `read_image(path, apply_exif_orientation=False)`.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path
from typing import Optional, Sequence, Tuple

import cv2  # imported before anything imports pycolmap (PNG writes break otherwise)
import numpy as np
from PIL import Image

from cpast_studio.data.npy_header_lock import NPY_HEADER_LOCK
from cpast_studio.utils.errors import CpastUserError

EXIF_ORIENTATION_TAG = 0x0112
LABEL_MAP_SUFFIX = ".npz"
# PIL modes of files that store one channel (plus, for LA, an alpha channel).
SINGLE_CHANNEL_MODES = {"1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "I;16N", "F"}
# JPEG decoders can decode at 1/2, 1/4 and 1/8 size directly (much faster than full size).
REDUCED_COLOR_FLAGS = {2: cv2.IMREAD_REDUCED_COLOR_2, 4: cv2.IMREAD_REDUCED_COLOR_4, 8: cv2.IMREAD_REDUCED_COLOR_8}
REDUCED_GRAY_FLAGS = {2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4, 8: cv2.IMREAD_REDUCED_GRAYSCALE_8}


def read_image(path: Path, apply_exif_orientation: bool = True, max_size: Optional[int] = None) -> np.ndarray:
    """uint8 [H, W] (single-channel file) or [H, W, 3] RGB.

    `max_size`: if given, the image is shrunk (never enlarged) so that its longest side is at
    most this; JPEGs are then decoded directly at reduced size, which is several times faster."""
    path = Path(path)
    data = _read_file_bytes(path)
    mode, file_format, orientation, size = _probe_header(data)
    flags = _decode_flags(mode, file_format, size, max_size)
    image = cv2.imdecode(data, flags)
    if image is None:
        raise CpastUserError(f"{path}: not a readable image file (corrupt or unsupported format).")
    image = _to_uint8(image, path)
    image = _to_gray_or_rgb(image, single_channel_file=mode in SINGLE_CHANNEL_MODES)
    if apply_exif_orientation:
        image = apply_orientation(image, orientation)
    if max_size is not None:
        image = shrink_to_max_size(image, max_size)
    return image


def read_image_size(path: Path) -> Tuple[int, int]:
    """(width, height) of the pixels as stored in the file (EXIF orientation NOT applied), read
    from the header without decoding where the format allows it."""
    path = Path(path)
    if not path.is_file():
        raise CpastUserError(f"{path}: image file not found.")
    if path.suffix.lower() == LABEL_MAP_SUFFIX:
        height, width = _label_map_shape(path)
        return width, height
    try:
        with Image.open(path) as image:  # reads the header only
            return image.size
    except Exception:  # noqa: BLE001 - let cv2 try (and name the file if it cannot)
        pass
    image = cv2.imdecode(_read_file_bytes(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CpastUserError(f"{path}: not a readable image file (corrupt or unsupported format).")
    return image.shape[1], image.shape[0]


def read_mask(path: Path, apply_exif_orientation: bool = False, ignored_labels: Sequence[int] = ()) -> np.ndarray:
    """bool [H, W]: True where pixels are kept (value > 0, COLMAP's convention; first channel of
    a multi-channel file; for a label map, a label not in `ignored_labels`). Orientation is left
    as stored, like COLMAP reads masks."""
    path = Path(path)
    if path.suffix.lower() == LABEL_MAP_SUFFIX:
        return ~np.isin(read_label_map(path), np.asarray(ignored_labels, dtype=np.int64))
    image = cv2.imdecode(_read_file_bytes(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise CpastUserError(f"{path}: not a readable mask image (corrupt or unsupported format).")
    if image.ndim == 3:
        image = image[:, :, 2 if image.shape[2] >= 3 else 0]  # red: the first channel in RGB order
    mask = image > 0
    if apply_exif_orientation:
        mask = apply_orientation(mask, _probe_header(_read_file_bytes(path))[2])
    return mask


def read_label_map(path: Path) -> np.ndarray:
    """int [H, W]: the class ids in a label map's arr_0."""
    try:
        with NPY_HEADER_LOCK, np.load(path) as archive:
            labels = archive["arr_0"]
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
        raise CpastUserError(f"{path}: not a label map (.npz with an arr_0 array: {type(error).__name__})") from error
    if labels.ndim != 2 or not np.issubdtype(labels.dtype, np.integer):
        raise CpastUserError(f"{path}: arr_0 must be a 2-D array of integer labels, got {labels.dtype} {labels.shape}")
    return labels


def _label_map_shape(path: Path) -> Tuple[int, ...]:
    """arr_0's shape from its .npy header, without decompressing the labels."""
    try:
        with NPY_HEADER_LOCK, zipfile.ZipFile(path) as archive, archive.open("arr_0.npy") as array:
            major, _ = np.lib.format.read_magic(array)
            read_header = np.lib.format.read_array_header_1_0 if major == 1 else np.lib.format.read_array_header_2_0
            shape, _, _ = read_header(array)
    except (OSError, ValueError, KeyError, zipfile.BadZipFile) as error:
        raise CpastUserError(f"{path}: not a label map (.npz with an arr_0 array: {type(error).__name__})") from error
    if len(shape) != 2:
        raise CpastUserError(f"{path}: arr_0 must be a 2-D array of labels, got shape {shape}")
    return shape


def write_image(path: Path, image: np.ndarray) -> None:
    """Write uint8 [H, W] / [H, W, 3] RGB / [H, W, 4] RGBA (or bool mask) as png or jpg, chosen
    by the suffix; parent folders are created."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        raise CpastUserError(f"{path}: can only write .png, .jpg or .jpeg images.")
    image = np.asarray(image)
    if image.dtype == bool:
        image = image.astype(np.uint8) * 255
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    elif image.ndim == 3 and image.shape[2] == 4:
        image = cv2.cvtColor(image, cv2.COLOR_RGBA2BGRA)
    params = [cv2.IMWRITE_JPEG_QUALITY, 95] if suffix != ".png" else []
    ok, encoded = cv2.imencode(suffix, np.ascontiguousarray(image), params)
    if not ok:
        raise CpastUserError(f"{path}: could not encode image of shape {image.shape}, dtype {image.dtype}.")
    path.parent.mkdir(parents=True, exist_ok=True)
    encoded.tofile(str(path))


def resize_image(image: np.ndarray, width: int, height: int, nearest: bool = False) -> np.ndarray:
    """Resize to width x height: INTER_AREA when shrinking photos (averages, no aliasing),
    INTER_LINEAR when enlarging, INTER_NEAREST for masks and labels (`nearest=True`)."""
    if image.shape[1] == width and image.shape[0] == height:
        return image
    if nearest:
        interpolation = cv2.INTER_NEAREST
    elif width <= image.shape[1] and height <= image.shape[0]:
        interpolation = cv2.INTER_AREA
    else:
        interpolation = cv2.INTER_LINEAR
    is_bool = image.dtype == bool
    source = image.astype(np.uint8) if is_bool else image
    resized = cv2.resize(source, (int(width), int(height)), interpolation=interpolation)
    return resized.astype(bool) if is_bool else resized


def shrink_to_max_size(image: np.ndarray, max_size: int) -> np.ndarray:
    """Shrink (never enlarge) so that the longest side is at most `max_size`."""
    height, width = image.shape[:2]
    factor = max_size / max(height, width)
    if factor >= 1.0:
        return image
    return resize_image(image, max(1, round(width * factor)), max(1, round(height * factor)))


def apply_orientation(image: np.ndarray, orientation: int) -> np.ndarray:
    """Turn stored pixels [H, W, ...] into displayed pixels for an EXIF orientation (1..8)."""
    transforms = {
        2: lambda a: a[:, ::-1],  # mirrored left-right
        3: lambda a: a[::-1, ::-1],  # rotated 180
        4: lambda a: a[::-1, :],  # mirrored top-bottom
        5: lambda a: a.swapaxes(0, 1),  # transposed
        6: lambda a: np.rot90(a, -1),  # needs 90 degrees clockwise
        7: lambda a: a.swapaxes(0, 1)[::-1, ::-1],  # transversed
        8: lambda a: np.rot90(a, 1),  # needs 90 degrees counter-clockwise
    }
    if orientation not in transforms:
        return image
    return np.ascontiguousarray(transforms[orientation](image))


def _read_file_bytes(path: Path) -> np.ndarray:  # [num_bytes] uint8
    if not path.is_file():
        raise CpastUserError(f"{path}: image file not found.")
    data = np.fromfile(str(path), dtype=np.uint8)  # unicode-safe, unlike cv2.imread
    if data.size == 0:
        raise CpastUserError(f"{path}: image file is empty (0 bytes).")
    return data


def _probe_header(data: np.ndarray):
    """(PIL mode, format, EXIF orientation, (width, height)) from the header; Nones (and
    orientation 1) for files PIL cannot parse (cv2 may still decode them)."""
    try:
        with Image.open(io.BytesIO(data.tobytes())) as image:
            orientation = int(image.getexif().get(EXIF_ORIENTATION_TAG, 1) or 1)
            return image.mode, image.format, orientation, image.size
    except Exception:  # noqa: BLE001 - any header problem: let cv2 try
        return None, None, 1, None


def _decode_flags(mode: Optional[str], file_format: Optional[str], size, max_size: Optional[int]) -> int:
    if max_size is None or file_format != "JPEG" or size is None:
        return cv2.IMREAD_UNCHANGED
    reduction = 1
    while reduction < 8 and max(size) / (reduction * 2) >= max_size:
        reduction *= 2
    if reduction == 1:
        return cv2.IMREAD_UNCHANGED
    flags = REDUCED_GRAY_FLAGS if mode in SINGLE_CHANNEL_MODES else REDUCED_COLOR_FLAGS
    return flags[reduction] | cv2.IMREAD_IGNORE_ORIENTATION


def _to_uint8(image: np.ndarray, path: Path) -> np.ndarray:
    if image.dtype == np.uint8:
        return image
    if image.dtype == np.uint16:
        return ((image.astype(np.uint32) + 128) // 257).astype(np.uint8)  # 65535 -> 255
    if image.dtype in (np.float32, np.float64):
        return (np.clip(np.nan_to_num(image), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    if image.dtype == np.int8:
        return (image.astype(np.int16) + 128).astype(np.uint8)
    raise CpastUserError(f"{path}: unsupported pixel type {image.dtype}.")


def _to_gray_or_rgb(image: np.ndarray, single_channel_file: bool) -> np.ndarray:
    """[H, W] for single-channel data, else [H, W, 3] RGB (alpha dropped)."""
    if image.ndim == 3 and image.shape[2] == 1:
        image = image[:, :, 0]
    if image.ndim == 2:
        return image
    if single_channel_file:  # gray + alpha decoded as BGRA
        return np.ascontiguousarray(image[:, :, 0])
    if image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
