"""Checkpoints: written atomically (temporary file + rename), found by step."""

from __future__ import annotations

import os
import re
import tempfile
from pathlib import Path
from typing import Any, Dict, Optional

import torch

from cpast_studio.utils.errors import CpastUserError

_CHECKPOINT_NAME = re.compile(r"^step-(\d{9})\.ckpt$")


def checkpoint_path(checkpoint_dir: Path, step: int) -> Path:
    return Path(checkpoint_dir) / f"step-{step:09d}.ckpt"


def save_checkpoint(checkpoint_dir: Path, step: int, payload: Dict[str, Any], keep_only_latest: bool) -> Path:
    """Write step-XXXXXXXXX.ckpt so that a crash at any moment leaves the previous one intact."""
    checkpoint_dir = Path(checkpoint_dir)
    checkpoint_dir.mkdir(parents=True, exist_ok=True)
    target = checkpoint_path(checkpoint_dir, step)
    for stale in checkpoint_dir.glob(".step-*.tmp"):  # left by a run killed while writing
        stale.unlink(missing_ok=True)
    handle, temporary = tempfile.mkstemp(dir=checkpoint_dir, prefix=".step-", suffix=".tmp")
    try:
        with os.fdopen(handle, "wb") as file:
            torch.save(payload, file)
            file.flush()
            os.fsync(file.fileno())
        os.replace(temporary, target)
        _fsync_directory(checkpoint_dir)  # the rename itself survives a power cut
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise
    if keep_only_latest:
        for older in checkpoint_dir.glob("step-*.ckpt"):
            if older != target:
                older.unlink(missing_ok=True)
    return target


def _fsync_directory(directory: Path) -> None:
    handle = os.open(directory, os.O_RDONLY)
    try:
        os.fsync(handle)
    finally:
        os.close(handle)


def find_checkpoint(checkpoint_dir: Path, step: Optional[int] = None) -> Path:
    """The checkpoint of `step`, or the latest one."""
    checkpoint_dir = Path(checkpoint_dir)
    steps = sorted(int(m.group(1)) for p in checkpoint_dir.glob("step-*.ckpt") if (m := _CHECKPOINT_NAME.match(p.name)))
    if not steps:
        raise CpastUserError(f"{checkpoint_dir}: no checkpoint (step-*.ckpt) found")
    if step is None:
        return checkpoint_path(checkpoint_dir, steps[-1])
    if step not in steps:
        raise CpastUserError(f"{checkpoint_dir}: no checkpoint for step {step} (have {steps})")
    return checkpoint_path(checkpoint_dir, step)


def load_checkpoint(path: Path, device: torch.device) -> Dict[str, Any]:
    try:
        payload = torch.load(path, map_location=device, weights_only=False)
    except Exception as error:  # a truncated or foreign file: the user's problem, not a bug
        raise CpastUserError(f"{path}: not a readable checkpoint ({type(error).__name__})") from error
    if not isinstance(payload, dict) or "pipeline" not in payload or "step" not in payload:
        raise CpastUserError(f"{path}: not a cpast checkpoint (missing 'step' or 'pipeline')")
    return payload
