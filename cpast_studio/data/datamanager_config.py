"""Config of the datamanager (torch-free)."""

from __future__ import annotations

from dataclasses import dataclass, field

from cpast_studio.configs.base_config import InstantiateConfig, Target
from cpast_studio.data.dataparsers.base_dataparser import DataParserConfig


@dataclass
class VanillaDataManagerConfig(InstantiateConfig):
    """Loads the photos once and serves random ray batches."""

    _target: Target = "cpast_studio.data.datamanager:VanillaDataManager"
    dataparser: DataParserConfig = field(default_factory=DataParserConfig)
    """Reads the dataset; methods set their default (cpast: COLMAP)."""
    train_num_rays_per_batch: int = 1024
    """Rays per training step."""
    eval_num_rays_per_batch: int = 1024
    """Rays per evaluation batch."""
