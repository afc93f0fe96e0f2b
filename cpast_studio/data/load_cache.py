"""The load's cache beside the workspace (`<data>/cpast_cache/`): what a second run on the same
photos would compute again (undistorted resized photos, gray flags, dense per-image lists) is read back instead.

An entry is named for what it serves (a photo at its size, a visibility file) and holds the key
of everything it was computed from, the files' size and modification time included: a changed
photo, mask or camera (a workspace processed again) is computed again and replaces its entry,
so the folder does not grow run after run. A workspace that cannot be written to just goes
uncached."""

from __future__ import annotations

import hashlib
import json
import os
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Any, Dict, Optional

import numpy as np

from cpast_studio.data.npy_header_lock import NPY_HEADER_LOCK

CACHE_FOLDER_NAME = "cpast_cache"
CACHE_VERSION = 1  # raise when what an entry holds changes meaning


def cache_folder(data: Path) -> Path:
    return Path(data) / CACHE_FOLDER_NAME


def file_stamp(path: Optional[Path]) -> Any:
    """What identifies a file's content for the cache: resolved path, size, modification time."""
    if path is None:
        return None
    stat = Path(path).stat()
    return [str(Path(path).resolve()), stat.st_size, stat.st_mtime_ns]


def cache_key(*parts: Any) -> str:
    """A file-name-safe digest of JSON-able parts."""
    text = json.dumps([CACHE_VERSION, *parts], sort_keys=True, default=str)
    return hashlib.sha1(text.encode()).hexdigest()


def read_arrays(path: Path) -> Optional[Dict[str, np.ndarray]]:
    """The cached arrays of an .npz, or None if absent or unreadable (then they are computed again)."""
    try:
        with NPY_HEADER_LOCK, np.load(path, allow_pickle=False) as stored:
            return {name: stored[name] for name in stored.files}
    except (OSError, ValueError, EOFError, zipfile.BadZipFile):
        return None


def write_arrays(path: Path, **arrays: np.ndarray) -> None:
    """Write an .npz atomically (a reader never sees half a file); on any OS error, warn and go on."""
    _write_atomically(path, lambda file: np.savez(file, **arrays))


def read_entry(path: Path, key: str) -> Optional[Dict[str, np.ndarray]]:
    """The arrays of the entry at `path` if they were computed from `key` (write_entry), else None."""
    stored = read_arrays(path)
    if stored is None or "key" not in stored or str(stored.pop("key")) != key:
        return None
    return stored


def write_entry(path: Path, key: str, **arrays: np.ndarray) -> None:
    """write_arrays, with the key of what they were computed from."""
    write_arrays(path, key=np.array(key), **arrays)


def read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


def write_json(path: Path, payload: dict) -> None:
    _write_atomically(path, lambda file: file.write(json.dumps(payload).encode()))


_warned = set()


def _write_atomically(path: Path, write) -> None:
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=".tmp_", suffix=path.suffix)
        with os.fdopen(descriptor, "wb") as file:
            write(file)
        os.replace(temporary, path)
    except OSError as error:
        if path.parent not in _warned:
            _warned.add(path.parent)
            print(f"warning: {path.parent}: cannot write the load cache ({error.strerror}); the next run loads again", file=sys.stderr)
