"""Writing rendered tensors as pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torch import Tensor

from cpast_studio.data.image_io import write_image


def tensor_to_uint8(image: Tensor) -> np.ndarray:  # [h, w, c] float in [0, 1] -> uint8
    return (image.detach().float().clamp(0, 1).cpu().numpy() * 255.0 + 0.5).astype(np.uint8)


def save_image_tensor(path: Path, image: Tensor) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    write_image(Path(path), tensor_to_uint8(image))
