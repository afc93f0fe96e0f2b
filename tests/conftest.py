"""Fixtures shared across the test folders: a tiny generated scene in Heritage-Recon's layout."""

import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def heritage_scene(tmp_path_factory) -> Path:
    """6 small color photos of the demo theater as NeuralRecon-W ships a scene: <scene>.tsv (5
    photos, 1 test), config.yaml, dense/images + dense/sparse, semantic maps, a georeferenced
    LiDAR-like theater.ply; gt_mesh.ply and scene.json besides. Read-only: copy it to break it."""
    folder = tmp_path_factory.mktemp("heritage") / "theater"
    subprocess.run([sys.executable, str(REPO / "examples" / "make_synthetic_scene.py"), "--output", str(folder),
                    "--num-views", "6", "--supersample", "1", "--dense-points", "3000", "--sparse-points", "300",
                    "--layout", "heritage-recon", "--gray-fraction", "0"], check=True, capture_output=True, timeout=300)
    return folder
