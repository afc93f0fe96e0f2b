"""Test setup: the repository root on sys.path, and cv2 imported before pycolmap (PNG writes
crash or hang with pycolmap 4.2.1 otherwise)."""

import sys
from pathlib import Path

import cv2  # noqa: F401 - first, see above
from PIL import Image  # noqa: F401

REPOSITORY_ROOT = Path(__file__).resolve().parents[2]
if str(REPOSITORY_ROOT) not in sys.path:
    sys.path.insert(0, str(REPOSITORY_ROOT))
