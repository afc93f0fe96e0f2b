"""ns-train METHOD [--data DIR] [options]: train a registered method."""

from __future__ import annotations

from pathlib import Path

from cpast_studio.engine.trainer_config import TrainerConfig
from cpast_studio.scripts.cli import run_cli
from cpast_studio.utils.errors import CpastUserError


def prepare_config(config: TrainerConfig) -> TrainerConfig:
    """Apply the top-level shortcuts (--data) and keep schedules in step with the run length."""
    dataparser = config.pipeline.datamanager.dataparser
    if config.data is not None:
        dataparser.data = config.data
    config.data = Path(dataparser.data)
    if not config.data.is_dir():
        raise CpastUserError(f"{config.data}: data folder not found")
    for group in config.optimizers.values():
        scheduler = group.get("scheduler")
        if scheduler is not None and hasattr(scheduler, "max_steps"):
            scheduler.max_steps = config.max_num_iterations
    config.set_timestamp()
    return config


def train(config: TrainerConfig) -> None:
    trainer = prepare_config(config).setup()
    trainer.setup()
    print(f"Run folder: {trainer.base_dir}")
    trainer.train()


def main() -> None:
    import tyro

    from cpast_studio.plugins.registry import discover_methods

    methods = discover_methods()
    if not methods:
        raise CpastUserError("no methods installed (entry-point group nerfstudio.method_configs is empty)")
    method_union = tyro.extras.subcommand_type_from_defaults(
        defaults={name: spec.config for name, spec in methods.items()},
        descriptions={name: spec.description for name, spec in methods.items()},
    )
    train(tyro.cli(method_union, description="Train a method on a COLMAP workspace."))


def entrypoint() -> None:
    run_cli(main)


if __name__ == "__main__":
    entrypoint()
