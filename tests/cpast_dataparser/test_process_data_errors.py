"""Bad input to ns-process-data: one line naming the file and the problem, exit status 2, no
traceback, nothing written; ns-train on photos without a model says to run ns-process-data."""

import sys
from pathlib import Path

import cv2  # before anything imports pycolmap
import numpy as np
import pytest

from cpast_dataparser.process_data import command
from cpast_studio.data.image_io import write_image
from cpast_studio.scripts import train as train_script


def error_line(capsys, monkeypatch, entrypoint, *args) -> str:
    """Run a command in this process; it must exit 2 with one `error: ` line on stderr."""
    monkeypatch.setattr(sys, "argv", ["ns-command", *map(str, args)])
    with pytest.raises(SystemExit) as exit_info:
        entrypoint()
    assert exit_info.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), lines
    return lines[0]


def process_data_error(capsys, monkeypatch, data: Path, output_dir: Path, *extra) -> str:
    return error_line(capsys, monkeypatch, command.entrypoint, "images", "--data", data, "--output-dir", output_dir, *extra)


def noise_photos(folder: Path, names, size=(200, 150)):
    """Photos of unrelated noise: readable, but no two show the same thing."""
    rng = np.random.default_rng(0)
    for name in names:
        write_image(folder / name, (rng.random((size[1], size[0])) * 255).astype(np.uint8))


def test_missing_photo_folder(capsys, monkeypatch, tmp_path):
    line = process_data_error(capsys, monkeypatch, tmp_path / "nowhere", tmp_path / "out")
    assert line == f"error: {tmp_path / 'nowhere'}: photo folder not found."


@pytest.mark.parametrize("photos, found", [([], "no photos"), (["a b é.jpg"], "only one photo (a b é.jpg)")])
def test_too_few_photos(capsys, monkeypatch, tmp_path, photos, found):
    folder = tmp_path / "photos é"
    folder.mkdir()
    (folder / "notes.txt").write_text("not a photo")
    noise_photos(folder, photos)
    line = process_data_error(capsys, monkeypatch, folder, tmp_path / "out")
    assert line.startswith(f"error: {folder}: {found} here (")
    assert "at least 2 overlapping photos" in line


def test_unreadable_photo(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png"])
    (tmp_path / "photos" / "vue générale.jpg").write_bytes(b"not a jpeg")
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "out")
    assert line.startswith(f"error: {tmp_path / 'photos' / 'vue générale.jpg'}: not a readable image file")


def test_photo_colmap_cannot_decode(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png"])
    cv2.imwrite(str(tmp_path / "photos" / "b.webp"), np.zeros((150, 200), np.uint8))  # the dataparser reads WebP, COLMAP does not
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "out")
    assert line.startswith(f"error: {tmp_path / 'photos' / 'b.webp'}: COLMAP could not read this photo")
    assert not (tmp_path / "out" / "database.db").exists()


def test_mask_of_another_size(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png", "b.png"])
    mask = tmp_path / "photos" / "masks" / "b.png.png"
    write_image(mask, np.ones((20, 30), dtype=bool))
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "out")
    assert line == f"error: {mask}: mask is 30x20 pixels but its photo {tmp_path / 'photos' / 'b.png'} is 200x150; a mask must have its photo's size."


def test_missing_masks_folder(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png", "b.png"])
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "out", "--masks", tmp_path / "no masks")
    assert line == f"error: {tmp_path / 'no masks'}: masks folder not found."


def test_workspace_inside_the_photo_folder(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png", "b.png"])
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "photos" / "workspace")
    assert line.startswith(f"error: {tmp_path / 'photos' / 'workspace'}: the workspace cannot be inside the photo folder")


def test_a_different_photo_of_the_same_name_is_kept(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png", "b.png"])
    noise_photos(tmp_path / "out" / "images", ["b.png"], size=(20, 20))
    before = (tmp_path / "out" / "images" / "b.png").read_bytes()
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "out")
    assert line.startswith(f"error: {tmp_path / 'out' / 'images' / 'b.png'}: another file of this name is already in the workspace")
    assert (tmp_path / "out" / "images" / "b.png").read_bytes() == before


@pytest.mark.parametrize("flag", ["--max-image-size", "--max-num-features"])
def test_nonpositive_sizes(capsys, monkeypatch, tmp_path, flag):
    line = process_data_error(capsys, monkeypatch, tmp_path, tmp_path / "out", flag, "0")
    assert line == f"error: {flag} must be positive, got 0."


def test_photos_without_anything_in_common_write_nothing(capsys, monkeypatch, tmp_path):
    noise_photos(tmp_path / "photos", ["a.png", "b.png", "c.png"])
    line = process_data_error(capsys, monkeypatch, tmp_path / "photos", tmp_path / "out")
    assert line.startswith(f"error: {tmp_path / 'photos'}: COLMAP could not pose any two of the 3 photos")
    assert list((tmp_path / "out").iterdir()) == []


def test_ns_train_on_photos_without_a_model_says_to_run_ns_process_data(capsys, monkeypatch, tmp_path):
    photos = tmp_path / "photos d'archive"
    noise_photos(photos, ["a.png", "b.png"])
    line = error_line(capsys, monkeypatch, train_script.entrypoint, "cpast-fast", "--data", photos, "--vis", "none")
    assert "no COLMAP sparse model found" in line
    assert f"run `ns-process-data images --data {photos} --output-dir {photos}-workspace`" in line


def test_photos_of_one_size_get_the_one_camera_note(capsys, monkeypatch, tmp_path):
    names = [f"scan_{index:02d}.png" for index in range(10)]
    noise_photos(tmp_path / "photos", names)
    monkeypatch.setattr(sys, "argv", ["ns-process-data", "images", "--data", str(tmp_path / "photos"), "--output-dir", str(tmp_path / "out")])
    with pytest.raises(SystemExit):  # noise: nothing to pose
        command.entrypoint()
    assert "note: all 10 photos are 200 x 150 px; if one camera took them, --camera-mode single" in capsys.readouterr().out
    from cpast_dataparser.process_data.photos import find_photos

    photos = find_photos(tmp_path / "photos", None)
    assert command.one_camera_hint(photos, "single") is None
    assert command.one_camera_hint(photos[:9], "per-image") is None  # too few to refine a shared camera
    noise_photos(tmp_path / "photos", ["scan_10.png"], size=(150, 200))
    assert command.one_camera_hint(find_photos(tmp_path / "photos", None), "per-image") is None  # two sizes
