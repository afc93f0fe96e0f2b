"""The output workspace: what an earlier run left is kept unless --overwrite, photos and masks
are copied in (names kept), and the model and database are put in place at the end."""

from __future__ import annotations

import filecmp
import shutil
from pathlib import Path
from typing import List

from cpast_dataparser.process_data.photos import Photo
from cpast_studio.utils.errors import CpastUserError

RUN_OUTPUTS = ("database.db", "sparse", "dense")
"""What a run writes besides the photos and masks: replaced as a whole with --overwrite."""


def check_output_folder(output_dir: Path, photos_folder: Path, photos: List[Photo], overwrite: bool) -> None:
    """Fail before any work if the run would lose something: a model or database of an earlier
    run (unless overwrite), a different file under a photo's or mask's name (unless overwrite),
    or an output folder inside the photo folder."""
    if output_dir.exists() and not output_dir.is_dir():
        raise CpastUserError(f"{output_dir}: exists and is not a folder.")
    if output_dir.resolve().is_relative_to(photos_folder.resolve()):
        raise CpastUserError(f"{output_dir}: the workspace cannot be inside the photo folder {photos_folder}; choose another --output-dir.")
    if overwrite:
        return
    for name in RUN_OUTPUTS:
        path = output_dir / name
        if path.is_file() or (path.is_dir() and any(path.iterdir())):
            raise CpastUserError(f"{path}: already there from an earlier run; pass --overwrite to replace it, or choose another --output-dir.")
    for source, target in _copies(output_dir, photos):
        if target.exists() and not filecmp.cmp(source, target, shallow=False):
            raise CpastUserError(f"{target}: another file of this name is already in the workspace (not {source}); pass --overwrite to replace it.")


def copy_photos_and_masks(output_dir: Path, photos: List[Photo]) -> None:
    """images/<name> and masks/<name>.png (COLMAP's mask names) for each photo, unless the
    workspace already holds that very file (processing a workspace in place)."""
    for source, target in _copies(output_dir, photos):
        if target.exists() and filecmp.cmp(source, target, shallow=False):
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(source, target)


def install_run_outputs(work_dir: Path, output_dir: Path, reconstruction) -> None:
    """Replace the earlier run's outputs (checked or --overwrite) by the database in `work_dir`
    and `reconstruction` (a pycolmap.Reconstruction) as the binary model sparse/0."""
    for name in RUN_OUTPUTS:
        remove(output_dir / name)
    model_folder = output_dir / "sparse" / "0"
    model_folder.mkdir(parents=True)
    reconstruction.write_binary(str(model_folder))
    shutil.move(str(work_dir / "database.db"), str(output_dir / "database.db"))


def _copies(output_dir: Path, photos: List[Photo]):
    """(source, target) of every file copied into the workspace; masks already in the
    workspace's masks folder stay as they are (the dataparser reads both mask namings)."""
    masks_folder = (output_dir / "masks").resolve()
    for photo in photos:
        yield photo.path, output_dir / "images" / photo.name
        if photo.mask is not None and not photo.mask.resolve().is_relative_to(masks_folder):
            yield photo.mask, output_dir / "masks" / f"{photo.name}.png"


def remove(path: Path) -> None:
    """Delete a file or a folder with what it holds, if there."""
    if path.is_dir():
        shutil.rmtree(path)
    elif path.exists():
        path.unlink()
