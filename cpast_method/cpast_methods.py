"""The cpast methods: NeuS-W + the dense geometry loss + the color appearance embedding loss.

`cpast` has the paper's settings (GPU); `cpast-fast` the same losses on `neus-w-fast` (CPU).
"""

from __future__ import annotations

from cpast_method.neus_w_methods import neus_w_fast_trainer_config, neus_w_trainer_config
from cpast_studio.engine.trainer_config import TrainerConfig
from cpast_studio.plugins.registry import MethodSpecification


def with_color_appearance_loss(config: TrainerConfig) -> TrainerConfig:
    """The paper's color appearance embedding loss, and what lets its few color photos show
    (docs/color.md); the color photos' rays keep their natural share of each batch."""
    model = config.pipeline.model
    model.color_loss = "luminance"
    model.sdf_field.color_output = "luminance_chroma"  # gray photos train luminance only
    model.sdf_field.chroma_sees_appearance = False  # chroma of the surface, not of the mostly gray embeddings
    model.chroma_loss_mult = 0.1  # a dark surface's hue counts as a bright one's (the RGB error weighs it by luminance^2)
    return config


def with_cpast_losses(config: TrainerConfig) -> TrainerConfig:
    model = config.pipeline.model
    model.geometry_loss = "dense"
    model.geometry_loss_mult = 0.1  # the paper's lambda
    model.occupancy_grid_seed = "dense"  # the points the geometry loss already relies on
    return with_color_appearance_loss(config)


def cpast_fast_trainer_config() -> TrainerConfig:
    """The paper's losses sized for a CPU; each default's measurements: docs/cpast_fast_defaults.md."""
    # 1200 steps: the quick start stays inside 10 minutes on 2 cores with the mesh.
    config = with_cpast_losses(neus_w_fast_trainer_config("cpast-fast", max_steps=1200))
    config.pipeline.model.geometry_loss_mult = 0.5  # a short run on a hash grid needs a stronger pull than 0.1
    config.pipeline.model.geometry_loss_points_from = "batch"  # the paper's one-image draw swelled the surface mid-run
    # Not in the paper: the SDF kept positive between each camera and the points it sees, so the
    # photometric loss cannot fill the space in front of them (the demo's porch).
    config.pipeline.model.free_space_loss_mult = 0.25
    return config


cpast = MethodSpecification(
    config=with_cpast_losses(neus_w_trainer_config("cpast", faster_method="cpast-fast")),
    description="cpast, the paper's settings: NeuS-W + dense geometry loss + color appearance loss (GPU).",
)
cpast_fast = MethodSpecification(
    config=cpast_fast_trainer_config(),
    description="cpast on a hash grid with small MLPs: a colored mesh in minutes on a CPU.",
)
