"""SIGTERM during ns-process-data: exit 143 without pycolmap's C++ stack dump, and the workspace
keeps nothing of the unfinished run (no model, no database, no temporary folder)."""

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow  # runs ns-process-data and stops it: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[2]
DEMO_IMAGES = REPO / "examples" / "theater" / "images"


def test_sigterm_while_posing_leaves_the_workspace_as_it_was(tmp_path):
    photos, workspace = tmp_path / "photos", tmp_path / "workspace"
    shutil.copytree(DEMO_IMAGES, photos)
    command = [str(Path(sys.executable).parent / "ns-process-data"), "images", "--data", str(photos), "--output-dir", str(workspace)]
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                               env={**os.environ, "PYTHONUNBUFFERED": "1"})
    for line in process.stdout:
        if line.startswith("[1/3]"):  # SIFT on 40 photos: the signal lands inside it
            break
    process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=120)
    assert process.returncode == 143, stderr
    assert "*** SIGTERM" not in stderr and "Traceback" not in stderr
    assert sorted(path.name for path in workspace.iterdir()) == []  # no sparse/, database.db or .ns-process-data-*
