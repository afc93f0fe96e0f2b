"""Per-image visible points (CSR over all images of a scene), and any subset's VisiblePointCloud."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Sequence

import numpy as np
import torch

from cpast_dataparser.fused_points import unique_within_lists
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


def lists_from_observations(observation_points: np.ndarray, observation_lists: np.ndarray, num_lists: int):
    """(offsets int64 [num_lists + 1], point indices int32 [k]) of flat (point, list) observations;
    list -1 drops an observation. Each list sorted, each point once."""
    keep = observation_lists >= 0
    points, lists = observation_points[keep], observation_lists[keep]
    order = np.lexsort((points, lists))
    offsets = np.concatenate([[0], np.cumsum(np.bincount(lists, minlength=num_lists))]).astype(np.int64)
    return unique_within_lists(offsets, points[order].astype(np.int32))


@dataclass
class ObservedPoints:
    """Points and the lists of the points each image sees (CSR): the scene's image i sees
    `point_indices[offsets[t]:offsets[t + 1]]` with t = list_of_image[i] (-1: no list, sees none)."""

    positions: np.ndarray  # [num_points, 3], float32, normalized frame
    colors: np.ndarray  # [num_points, 3], uint8
    offsets: np.ndarray  # [num_lists + 1], int64
    point_indices: np.ndarray  # [num_observations], int32, increasing within each list
    list_of_image: np.ndarray  # [num_all_images], int64

    def for_images(self, selected: np.ndarray) -> VisiblePointCloud:
        """The selected images' lists, in the order of `selected`; no copy where they are
        consecutive in the table already (a split of all images)."""
        lists = self.list_of_image[np.asarray(selected, dtype=np.int64)]
        starts = np.where(lists >= 0, self.offsets[np.maximum(lists, 0)], 0)  # [num_selected]
        ends = np.where(lists >= 0, self.offsets[np.maximum(lists, 0) + 1], 0)
        counts = ends - starts
        nonempty = counts > 0
        first, last = starts[nonempty], ends[nonempty]
        if len(first) and np.array_equal(first[1:], last[:-1]):
            point_indices = self.point_indices[first[0] : last[-1]]
        else:
            point_indices = np.concatenate([self.point_indices[a:b] for a, b in zip(first, last)] + [np.zeros(0, np.int32)])
        return VisiblePointCloud(
            positions=torch.as_tensor(self.positions),
            colors=torch.as_tensor(self.colors),
            offsets=torch.as_tensor(np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)),
            point_indices=torch.as_tensor(point_indices),
        )
