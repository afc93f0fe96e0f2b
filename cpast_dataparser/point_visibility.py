"""Per-image visible points (CSR) from flat observation lists, for any subset of the images."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Sequence

import numpy as np
import torch

from cpast_studio.data.point_cloud import VisiblePointCloud


def positions_by_name(names_to_map: Sequence[str], model_names: Sequence[str]) -> np.ndarray:
    """[len(names_to_map)]: each name's position in model_names, -1 where it is not there."""
    position_of: Dict[str, int] = {name: i for i, name in enumerate(model_names)}
    return np.array([position_of.get(name, -1) for name in names_to_map], dtype=np.int64)


def positions_by_image_id(observation_image_ids: np.ndarray, model_image_ids: Sequence[int]) -> np.ndarray:
    """[num_observations]: position of each observation's image_id in model_image_ids, else -1."""
    ids = np.asarray(model_image_ids, dtype=np.int64)
    if len(ids) == 0 or len(observation_image_ids) == 0:
        return np.full(len(observation_image_ids), -1, dtype=np.int64)
    order = np.argsort(ids)
    found = np.clip(np.searchsorted(ids[order], observation_image_ids), 0, len(ids) - 1)
    positions = order[found]
    return np.where(ids[positions] == observation_image_ids, positions, -1)


@dataclass
class ObservedPoints:
    """Points with flat observations over ALL images; `for_images` makes a split's CSR."""

    positions: np.ndarray  # [num_points, 3], normalized frame
    colors: np.ndarray  # [num_points, 3], uint8
    observation_points: np.ndarray  # [num_observations]: point index
    observation_images: np.ndarray  # [num_observations]: position among all images, -1 = none
    num_all_images: int

    def for_images(self, selected: np.ndarray) -> VisiblePointCloud:
        return visible_point_cloud(
            self.positions, self.colors, self.observation_points, self.observation_images, self.num_all_images, selected
        )


def visible_point_cloud(
    positions: np.ndarray,  # [num_points, 3], normalized frame
    colors: np.ndarray,  # [num_points, 3], uint8
    observation_points: np.ndarray,  # [num_observations]: point index
    observation_images: np.ndarray,  # [num_observations]: position among all images, -1 = none
    num_all_images: int,
    selected: np.ndarray,  # [num_selected]: positions of the split's images, in output order
) -> VisiblePointCloud:
    """Points seen by each selected image, each point once per image, sorted by point index."""
    output_position = np.full(num_all_images + 1, -1, dtype=np.int64)  # last slot: "no image"
    output_position[selected] = np.arange(len(selected))
    image_of_observation = output_position[observation_images]  # -1 maps to the "no image" slot
    keep = image_of_observation >= 0
    num_points = max(len(positions), 1)
    keys = np.unique(image_of_observation[keep] * num_points + observation_points[keep])  # sorted by image, point
    counts = np.bincount(keys // num_points, minlength=len(selected))
    return VisiblePointCloud(
        positions=torch.as_tensor(np.asarray(positions, dtype=np.float32)),
        colors=torch.as_tensor(np.asarray(colors, dtype=np.uint8)),
        offsets=torch.as_tensor(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)),
        point_indices=torch.as_tensor(keys % num_points),
    )
