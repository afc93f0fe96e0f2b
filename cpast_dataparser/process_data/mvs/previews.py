"""PNG pictures of a photo's depth and normal maps: photo | depth (near bright, far dark, none
black) | normal (camera frame, as RGB), side by side."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from cpast_studio.data.image_io import write_image


def write_preview(path: Path, gray: np.ndarray, depth: np.ndarray, normal: np.ndarray) -> None:
    """gray [H, W] in [0, 1], depth [H, W] (0: none), normal [H, W, 3] -> one RGB PNG [H, 3 W]."""
    photo = np.repeat((np.clip(gray, 0, 1) * 255).astype(np.uint8)[..., None], 3, axis=2)
    has_depth = depth > 0
    depth_picture = np.zeros_like(photo)
    if has_depth.any():
        low, high = np.percentile(depth[has_depth], (2, 98))
        nearness = 1.0 - np.clip((depth - low) / max(high - low, 1e-12), 0, 1)
        colored = cv2.applyColorMap((nearness * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
        depth_picture[has_depth] = colored[has_depth]
    normal_picture = np.where(has_depth[..., None], ((np.clip(-normal, -1, 1) + 1) * 127.5).astype(np.uint8), 0)
    write_image(path, np.concatenate([photo, depth_picture, normal_picture], axis=1))
