"""cpast_studio.data.image_io: file modes, unicode paths, EXIF orientation, errors, resizing."""

import io

import cv2
import numpy as np
import pytest
from PIL import Image, ImageOps

from cpast_studio.data.image_io import read_image, read_image_size, read_mask, resize_image, write_image
from cpast_studio.utils.errors import CpastUserError


def gradient_rgb(height=32, width=48):
    ys, xs = np.mgrid[0:height, 0:width]
    return np.stack([xs * 5 % 256, ys * 7 % 256, (xs + ys) * 3 % 256], axis=-1).astype(np.uint8)


@pytest.mark.parametrize("suffix", [".png", ".jpg"])
def test_unicode_path_round_trip_keeps_rgb_order(tmp_path, suffix):
    path = tmp_path / "Fotos mit Leerzeichen" / f"Théâtre фото 1{suffix}"
    image = np.zeros((20, 30, 3), np.uint8)
    image[:, :, 0] = 220  # red
    write_image(path, image)
    loaded = read_image(path)
    assert loaded.shape == (20, 30, 3) and loaded.dtype == np.uint8
    assert loaded[..., 0].mean() > 200 and loaded[..., 2].mean() < 20
    assert read_image_size(path) == (30, 20)


def test_single_channel_file_gives_2d(tmp_path):
    gray = gradient_rgb()[..., 0]
    write_image(tmp_path / "g.png", gray)
    assert np.array_equal(read_image(tmp_path / "g.png"), gray)


def test_16_bit_gray_and_color_become_8_bit(tmp_path):
    gray16 = (np.arange(256, dtype=np.uint16).reshape(16, 16)) * 257
    cv2.imwrite(str(tmp_path / "g16.png"), gray16)
    assert np.array_equal(read_image(tmp_path / "g16.png"), np.arange(256, dtype=np.uint8).reshape(16, 16))
    rgb16 = gradient_rgb().astype(np.uint16) * 257
    cv2.imwrite(str(tmp_path / "c16.png"), rgb16[..., ::-1])
    assert np.array_equal(read_image(tmp_path / "c16.png"), gradient_rgb())


def test_palette_rgba_and_gray_alpha_png(tmp_path):
    rgb = gradient_rgb()
    Image.fromarray(rgb).quantize(64).save(tmp_path / "p.png")
    palette = read_image(tmp_path / "p.png")
    assert palette.shape == rgb.shape and np.abs(palette.astype(int) - rgb).mean() < 12
    Image.fromarray(np.dstack([rgb, np.full(rgb.shape[:2], 128, np.uint8)])).save(tmp_path / "rgba.png")
    assert np.array_equal(read_image(tmp_path / "rgba.png"), rgb)
    Image.fromarray(rgb[..., 1]).convert("LA").save(tmp_path / "la.png")
    assert np.array_equal(read_image(tmp_path / "la.png"), rgb[..., 1])


def test_cmyk_jpeg_gives_rgb(tmp_path):
    rgb = gradient_rgb()
    Image.fromarray(rgb).convert("CMYK").save(tmp_path / "cmyk.jpg", quality=95)
    loaded = read_image(tmp_path / "cmyk.jpg")
    assert loaded.shape == rgb.shape and np.abs(loaded.astype(int) - rgb).mean() < 6


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_applied_like_pil_or_ignored_like_colmap(tmp_path, orientation):
    rgb = np.zeros((16, 24, 3), np.uint8)
    rgb[:4, :6] = 255  # a marked corner
    exif = Image.Exif()
    exif[0x0112] = orientation
    path = tmp_path / f"o{orientation}.jpg"
    Image.fromarray(rgb).save(path, exif=exif.tobytes(), quality=95)
    expected = np.asarray(ImageOps.exif_transpose(Image.open(path)))
    assert np.array_equal(read_image(path), expected)
    raw = read_image(path, apply_exif_orientation=False)
    assert np.array_equal(raw, np.asarray(Image.open(path).convert("RGB")))
    assert read_image_size(path) == (24, 16)


@pytest.mark.parametrize("content", [b"", b"not an image at all"])
def test_unreadable_files_name_the_file(tmp_path, content):
    path = tmp_path / "broken photo.jpg"
    path.write_bytes(content)
    with pytest.raises(CpastUserError, match="broken photo.jpg"):
        read_image(path)
    with pytest.raises(CpastUserError, match="broken photo.jpg"):
        read_mask(path)


def test_missing_file(tmp_path):
    with pytest.raises(CpastUserError, match="nothere.png"):
        read_image(tmp_path / "nothere.png")


def test_read_mask_first_channel_nonzero_is_kept(tmp_path):
    mask = np.zeros((10, 12, 3), np.uint8)
    mask[2:5, 3:7, 0] = 1
    mask[:, :, 1] = 255  # other channels are ignored
    write_image(tmp_path / "m.png", mask)
    loaded = read_mask(tmp_path / "m.png")
    assert loaded.dtype == bool and loaded.shape == (10, 12) and loaded.sum() == 12 and loaded[3, 4]


def test_max_size_decodes_jpeg_small(tmp_path):
    rgb = cv2.resize(gradient_rgb(), (800, 600), interpolation=cv2.INTER_LINEAR)
    write_image(tmp_path / "big.jpg", rgb)
    small = read_image(tmp_path / "big.jpg", max_size=200)
    assert small.shape == (150, 200, 3)
    write_image(tmp_path / "big_gray.jpg", rgb[..., 0])
    assert read_image(tmp_path / "big_gray.jpg", max_size=200).shape == (150, 200)
    assert read_image(tmp_path / "big.jpg", max_size=5000).shape == (600, 800, 3)


def test_resize_area_for_photos_nearest_for_masks():
    checker = (np.indices((8, 8)).sum(0) % 2 * 255).astype(np.uint8)
    assert np.all(np.abs(resize_image(checker, 4, 4).astype(int) - 128) <= 1)  # averaged, no aliasing
    labels = np.kron(np.array([[0, 1], [2, 3]], np.uint8), np.ones((4, 4), np.uint8))
    assert set(np.unique(resize_image(labels, 3, 3, nearest=True))) <= {0, 1, 2, 3}
    mask = labels > 1
    resized = resize_image(mask, 2, 2, nearest=True)
    assert resized.dtype == bool and resized.tolist() == [[False, False], [True, True]]


def test_write_rejects_unknown_suffix(tmp_path):
    with pytest.raises(CpastUserError, match="x.gif"):
        write_image(tmp_path / "x.gif", np.zeros((2, 2), np.uint8))


def test_pil_probe_does_not_need_a_real_path(tmp_path):
    buffer = io.BytesIO()
    Image.fromarray(gradient_rgb()).save(buffer, format="PNG")
    path = tmp_path / "ü.png"
    path.write_bytes(buffer.getvalue())
    assert read_image_size(path) == (48, 32)


def test_a_label_map_masks_its_ignored_labels_and_has_a_size(tmp_path):
    """A semantic map as NeuralRecon-W's prepare_semantic_maps.py writes it (np.savez_compressed of
    int64 ADE20K labels): the ignored labels are masked, others kept; its size comes from the
    .npy header; a damaged file names itself."""
    labels = np.full((30, 40), 2, dtype=np.int64)  # sky
    labels[10:20, 5:15] = 12  # a person
    labels[0, :] = 20  # a car
    np.savez_compressed(tmp_path / "Théâtre 1908.npz", labels)
    mask = read_mask(tmp_path / "Théâtre 1908.npz", ignored_labels=(12, 20, 127, 116))
    assert mask.shape == (30, 40) and (~mask).sum() == 100 + 40 and mask[25, 30]
    assert read_mask(tmp_path / "Théâtre 1908.npz").all()  # nothing ignored: all kept
    assert read_image_size(tmp_path / "Théâtre 1908.npz") == (40, 30)
    np.savez_compressed(tmp_path / "floats.npz", labels.astype(np.float32))
    with pytest.raises(CpastUserError, match="floats.npz: arr_0 must be a 2-D array of integer labels"):
        read_mask(tmp_path / "floats.npz", ignored_labels=(12,))
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not really")
    with pytest.raises(CpastUserError, match="broken.npz: not a label map"):
        read_image_size(tmp_path / "broken.npz")
