"""A point cloud with, for each image, the points visible from it (COLMAP fused.ply.vis, tracks)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence

import numpy as np
import torch
from torch import Tensor


@dataclass
class VisiblePointCloud:
    """Points plus per-image visibility stored compactly (CSR): image i sees
    `point_indices[offsets[i]:offsets[i + 1]]`."""

    positions: Tensor  # [num_points, 3], float32, normalized scene frame
    colors: Tensor  # [num_points, 3], uint8
    offsets: Tensor  # [num_images + 1], long
    point_indices: Tensor  # [num_observations], int32 (a point index; 4 bytes for millions of observations)

    @staticmethod
    def from_lists(positions: np.ndarray, colors: np.ndarray, visible_per_image: Sequence[np.ndarray]) -> "VisiblePointCloud":
        """Build from one index array per image."""
        counts = np.array([len(indices) for indices in visible_per_image], dtype=np.int64)
        offsets = np.concatenate([[0], np.cumsum(counts)])
        flat = np.concatenate([np.asarray(i, dtype=np.int32) for i in visible_per_image]) if len(visible_per_image) else np.zeros(0, np.int32)
        return VisiblePointCloud(
            positions=torch.as_tensor(np.asarray(positions, dtype=np.float32)),
            colors=torch.as_tensor(np.asarray(colors, dtype=np.uint8)),
            offsets=torch.as_tensor(offsets),
            point_indices=torch.as_tensor(flat),
        )

    @property
    def num_images(self) -> int:
        return self.offsets.shape[0] - 1

    def indices_visible_from(self, image_index: int) -> Tensor:  # [k]
        return self.point_indices[self.offsets[image_index] : self.offsets[image_index + 1]]

    def points_visible_from(self, image_index: int) -> Tensor:  # [k, 3]
        return self.positions[self.indices_visible_from(image_index)]

    def to(self, device) -> "VisiblePointCloud":
        return VisiblePointCloud(*(t.to(device) for t in (self.positions, self.colors, self.offsets, self.point_indices)))
