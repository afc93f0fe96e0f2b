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
    color_ray_share: float = 0.0
    """Share of each training batch drawn from the color photos, when the dataparser flags the others gray (0: uniform over all pixels)."""
    eval_num_rays_per_batch: int = 1024
    """Rays per evaluation batch."""
    cache_photos: bool = True
    """Keep the resized, undistorted photos in <data>/cpast_cache/ so the next run on this workspace reads them back (a changed photo is loaded again)."""
