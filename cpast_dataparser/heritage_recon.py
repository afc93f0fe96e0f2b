"""NeuralRecon-W's Heritage-Recon scene folders, as they are distributed:

    <scene>/<scene>.tsv          filename, id, split (train / test), dataset; tab-separated
    <scene>/config.yaml          origin, radius, eval_bbx, sfm2gt, ... (cpast_studio/evaluation/scene_config.py)
    <scene>/dense/images/        the photos
    <scene>/dense/sparse/        the COLMAP model
    <scene>/semantic_maps/<stem>.npz   ADE20K labels per pixel (arr_0), as prepare_semantic_maps.py writes them
    <scene>/<scene>.ply          the LiDAR ground truth (for ns-eval-mesh only)

Photos are matched to the tsv by file name: its id column does not match the model's image
ids (NeuralRecon-W's loader warns not to use it). A semantic map is named after the photo's
name up to its first dot, as prepare_semantic_maps.py names it (`<stem>.npz` also works).
"""

from __future__ import annotations

import csv
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Dict, List, Optional, Sequence

from cpast_studio.evaluation.scene_config import SceneConfig, read_scene_config
from cpast_studio.utils.errors import CpastUserError

SCENE_CONFIG = "config.yaml"
IMAGES = Path("dense/images")
SEMANTIC_MAPS = "semantic_maps"
SPLITS = ("train", "test")


@dataclass
class HeritageReconFiles:
    tsv_path: Path
    splits: Dict[str, str]  # photo name -> "train" or "test", in the tsv's order
    scene_config: SceneConfig


def is_heritage_recon(data: Path) -> bool:
    """A Heritage-Recon folder: dense/images beside a .tsv or a config.yaml, and no images/."""
    marked = (data / SCENE_CONFIG).is_file() or any(data.glob("*.tsv"))
    return marked and (data / IMAGES).is_dir() and not (data / "images").is_dir()


def read_heritage_recon_files(data: Path) -> HeritageReconFiles:
    tsv_files = sorted(data.glob("*.tsv"))
    if len(tsv_files) != 1:
        found = ", ".join(path.name for path in tsv_files) or "none"
        raise CpastUserError(f"{data}: a Heritage-Recon scene needs exactly one <scene>.tsv with the train/test split (found: {found}).")
    if not (data / SCENE_CONFIG).is_file():
        raise CpastUserError(f"{data / SCENE_CONFIG}: not found (a Heritage-Recon scene's origin, radius, eval_bbx and sfm2gt).")
    return HeritageReconFiles(tsv_files[0], read_split(tsv_files[0]), read_scene_config(data / SCENE_CONFIG))


def read_split(path: Path) -> Dict[str, str]:
    """{filename: split} from a Heritage-Recon tsv; a missing column or a bad row names the line."""
    try:
        with open(path, newline="", encoding="utf-8") as file:
            rows = list(csv.DictReader(file, delimiter="\t"))
    except (OSError, UnicodeDecodeError, csv.Error) as error:
        raise CpastUserError(f"{path}: cannot read the tsv ({type(error).__name__}: {error})") from error
    if not rows or not {"filename", "split"} <= set(rows[0]):
        raise CpastUserError(f"{path}: needs tab-separated columns filename and split (Heritage-Recon's filename, id, split, dataset)")
    splits: Dict[str, str] = {}
    for line, row in enumerate(rows, start=2):
        name, split = (row.get("filename") or "").strip(), (row.get("split") or "").strip().lower()
        if not name or split not in SPLITS:
            raise CpastUserError(f"{path}: line {line}: needs a filename and a split of train or test, got {name!r}, {row.get('split')!r}")
        if name in splits:
            raise CpastUserError(f"{path}: line {line}: {name} is listed twice")
        splits[name] = split
    return splits


def kept_and_left_out(model_names: Sequence[str], splits: Dict[str, str], tsv_path: Path) -> List[bool]:
    """Which model images the tsv lists (the others are left out); says what it leaves out."""
    kept = [name in splits for name in model_names]
    left_out = [name for name, keep in zip(model_names, kept) if not keep]
    unknown = sorted(set(splits) - set(model_names))
    if left_out:
        print(f"{tsv_path}: {len(left_out)} image(s) of the model are not in the tsv, left out (e.g. {left_out[0]})")
    if unknown:
        print(f"warning: {tsv_path}: {len(unknown)} row(s) name no image of the model, skipped (e.g. {unknown[0]})", file=sys.stderr)
    if not any(kept):
        raise CpastUserError(f"{tsv_path}: none of its filenames is an image of the model (names look like: {', '.join(model_names[:3])})")
    return kept


def semantic_map_files(data: Path, names: Sequence[str]) -> List[Optional[Path]]:
    """Each photo's semantic map, or None; says how many photos have none."""
    folder = data / SEMANTIC_MAPS
    maps = [semantic_map_file(folder, name) for name in names]
    missing = [name for name, path in zip(names, maps) if path is None]
    if missing:
        where = f"{folder}: no semantic map for" if folder.is_dir() else f"{folder}: not found, so nothing is masked in"
        print(f"warning: {where} {len(missing)} of {len(names)} photos (e.g. {missing[0]})", file=sys.stderr)
    return maps


def semantic_map_file(folder: Path, name: str) -> Optional[Path]:
    """semantic_maps/<name up to its first dot>.npz (prepare_semantic_maps.py's), else <stem>.npz."""
    for candidate in (folder / f"{name.split('.')[0]}.npz", (folder / name).with_suffix(".npz")):
        if candidate.is_file():
            return candidate
    return None
