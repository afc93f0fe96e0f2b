"""Where `ns-process-data dense` reads and writes: the workspace's sparse model and photos, and
dense/ of the output folder, written in a temporary folder and put in place once complete (an
earlier run's dense/ is kept unless --overwrite; a failed run leaves it as it was)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Optional, Tuple

from cpast_dataparser import colmap_model
from cpast_dataparser.process_data import photos as photo_files
from cpast_dataparser.process_data import workspace
from cpast_studio.utils.errors import CpastUserError


def dense_inputs(data: Path) -> Tuple[Path, Path, Optional[Path]]:
    """(sparse model folder, images folder, masks folder or None) of a workspace."""
    if not data.is_dir():
        raise CpastUserError(f"{data}: workspace folder not found.")
    model_folder = colmap_model.find_model_folder(data, None)
    if model_folder == data / "dense" / "sparse":
        raise CpastUserError(f"{data}: no sparse model in sparse/0 or sparse/ (dense/sparse is what dense stereo writes, not its input).")
    images = data / "images"
    if not images.is_dir():
        raise CpastUserError(f"{images}: the workspace has no images/ folder (the photos of {model_folder}).")
    masks = data / "masks"
    return model_folder, images, masks if masks.is_dir() else None


def prepare_output(data: Path, output_dir: Path, overwrite: bool) -> Tuple[Path, Path, Optional[Path]]:
    """Check that the run loses nothing (unless overwrite) and, for another output folder, copy
    the workspace there (photos, masks, model as sparse/0); the inputs to read from then."""
    model_folder, images, masks = dense_inputs(data)
    if output_dir.resolve() == data.resolve():
        dense = output_dir / "dense"
        if not overwrite and (dense.is_file() or (dense.is_dir() and any(dense.iterdir()))):
            raise CpastUserError(f"{dense}: already there from an earlier run; pass --overwrite to replace it, or choose another --output-dir.")
        return model_folder, images, masks
    photos = photo_files.find_photos(images, masks)
    workspace.check_output_folder(output_dir, images, photos, overwrite)
    if output_dir.resolve().is_relative_to(data.resolve()):
        raise CpastUserError(f"{output_dir}: the output folder cannot be inside the workspace {data}; choose another --output-dir.")
    workspace.copy_photos_and_masks(output_dir, photos)
    for name in workspace.RUN_OUTPUTS:
        workspace.remove(output_dir / name)
    shutil.copytree(model_folder, output_dir / "sparse" / "0")
    return output_dir / "sparse" / "0", output_dir / "images", (output_dir / "masks") if masks is not None else None


def install_dense(new_dense: Path, output_dir: Path) -> None:
    """Replace output_dir/dense by the completed `new_dense`."""
    workspace.remove(output_dir / "dense")
    shutil.move(str(new_dense), str(output_dir / "dense"))
