"""ModelConfig: settings every model has (torch-free)."""

from __future__ import annotations

from dataclasses import dataclass

from cpast_studio.configs.base_config import InstantiateConfig, Target


@dataclass
class ModelConfig(InstantiateConfig):
    """Base config of a model."""

    _target: Target = "cpast_studio.models.base_model:Model"
    eval_num_rays_per_chunk: int = 4096
    """Rays per forward pass when rendering whole images (bounds memory)."""
