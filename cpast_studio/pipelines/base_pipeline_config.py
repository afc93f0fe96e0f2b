"""Config of the pipeline (torch-free)."""

from __future__ import annotations

from dataclasses import dataclass, field

from cpast_studio.configs.base_config import InstantiateConfig, Target
from cpast_studio.data.datamanager_config import VanillaDataManagerConfig
from cpast_studio.models.base_model_config import ModelConfig


@dataclass
class VanillaPipelineConfig(InstantiateConfig):
    """A datamanager feeding a model."""

    _target: Target = "cpast_studio.pipelines.base_pipeline:VanillaPipeline"
    datamanager: VanillaDataManagerConfig = field(default_factory=VanillaDataManagerConfig)
    """Where rays and pixels come from."""
    model: ModelConfig = field(default_factory=ModelConfig)
    """The method's model."""
