"""DataParser: turns a dataset on disk into DataparserOutputs (nerfstudio's interface)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Dict, List, Literal, Optional, Tuple

import numpy as np

from cpast_studio.configs.base_config import InstantiateConfig, Target

if TYPE_CHECKING:  # torch is imported lazily: configs in this module are built for --help
    from torch import Tensor

    from cpast_studio.cameras.cameras import Cameras
    from cpast_studio.data.scene_box import SceneBox

Split = Literal["train", "val", "test"]


class MetadataKey:
    """Names of the entries of `DataparserOutputs.metadata`, written once."""

    IS_GRAY = "is_gray"  # bool [num_images]: photo carries no scene color (gray or toned print)
    DENSE_POINTS = "dense_points"  # VisiblePointCloud from fused.ply + fused.ply.vis
    DENSE_POINTS_PATH = "dense_points_path"  # Path where the dense points are (or were looked for)
    SPARSE_POINTS = "sparse_points"  # VisiblePointCloud from points3D and their tracks
    CAMERA_TO_WORLDS = "camera_to_worlds"  # float [num_images, 3, 4]: the training poses, centres in [:, :, 3] (added by the pipeline)
    IMAGE_SELECTION = "image_selection"  # JSON-ready dict: which photos train, evaluate, count as gray (dataparser_images.json)


@dataclass
class DataparserOutputs:
    """Everything a datamanager needs, in the normalized scene frame."""

    image_filenames: List[Path]
    cameras: Cameras
    scene_box: SceneBox
    mask_filenames: Optional[List[Optional[Path]]] = None
    """Per image, a mask (0 = ignore; or a .npz label map) or None."""
    mask_ignored_labels: Tuple[int, ...] = ()
    """The labels masked out where a mask is a label map (semantic segmentation)."""
    dataparser_transform: Optional[Tensor] = None
    """[3, 4]: normalized = dataparser_scale * (transform @ [world; 1])."""
    dataparser_scale: float = 1.0
    metadata: Dict[str, Any] = field(default_factory=dict)

    def __post_init__(self):
        if self.dataparser_transform is None:
            import torch

            self.dataparser_transform = torch.eye(4)[:3]

    def world_to_normalized(self, points: np.ndarray) -> np.ndarray:  # [n, 3] -> [n, 3]
        transform = self.dataparser_transform.double().numpy()
        return self.dataparser_scale * (points @ transform[:, :3].T + transform[:, 3])

    def normalized_to_world(self, points: np.ndarray) -> np.ndarray:  # [n, 3] -> [n, 3]
        return transform_normalized_to_world(points, self.dataparser_transform.double().numpy(), self.dataparser_scale)

    def save_dataparser_transform(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        payload = {"transform": self.dataparser_transform.tolist(), "scale": float(self.dataparser_scale)}
        path.write_text(json.dumps(payload, indent=2))

    def save_image_selection(self, path: Path) -> None:
        """The dataparser's record of the photos it chose, if it keeps one (dataparser_images.json)."""
        selection = self.metadata.get(MetadataKey.IMAGE_SELECTION)
        if selection is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(selection, indent=1, ensure_ascii=False), encoding="utf-8")


def transform_normalized_to_world(points: np.ndarray, transform: np.ndarray, scale: float) -> np.ndarray:
    """Inverse of the dataparser transform: [n, 3] normalized points -> COLMAP world frame."""
    rotation, translation = transform[:, :3], transform[:, 3]
    return (points / scale - translation) @ np.linalg.inv(rotation).T


def load_dataparser_transform(path: Path):
    """(transform [3, 4], scale) from a dataparser_transforms.json."""
    payload = json.loads(Path(path).read_text())
    return np.asarray(payload["transform"], dtype=np.float64), float(payload["scale"])


@dataclass
class DataParserConfig(InstantiateConfig):
    """Base config of a dataparser."""

    _target: Target = "cpast_studio.data.dataparsers.base_dataparser:DataParser"
    data: Path = Path()
    """Dataset folder."""


class DataParser:
    """Reads a dataset; subclasses implement `_generate_dataparser_outputs`."""

    def __init__(self, config: DataParserConfig):
        self.config = config

    def get_dataparser_outputs(self, split: Split = "train") -> DataparserOutputs:
        return self._generate_dataparser_outputs(split)

    def _generate_dataparser_outputs(self, split: Split) -> DataparserOutputs:
        raise NotImplementedError
