"""ns-train METHOD [--data DIR] [options]: train a registered method."""

from __future__ import annotations

import sys
from pathlib import Path

from cpast_studio.engine.trainer_config import TrainerConfig
from cpast_studio.utils.cli import run_cli
from cpast_studio.utils.errors import CpastUserError


def prepare_config(config: TrainerConfig) -> TrainerConfig:
    """Apply the top-level shortcuts (--data, --vis auto) and keep schedules in step with the run length."""
    dataparser = config.pipeline.datamanager.dataparser
    if config.data is not None:
        dataparser.data = config.data
    if not Path(dataparser.data).is_dir():
        raise CpastUserError(f"{dataparser.data}: data folder not found")
    # Absolute in the run's config.yml, so that ns-extract-mesh, ns-render and --resume find it from any folder.
    dataparser.data = config.data = Path(dataparser.data).resolve()
    if config.machine.num_devices < 1:
        raise CpastUserError(f"--machine.num-devices must be at least 1, got {config.machine.num_devices}")
    for group in config.optimizers.values():
        scheduler = group.get("scheduler")
        if scheduler is not None and hasattr(scheduler, "max_steps"):
            scheduler.max_steps = config.max_num_iterations
    if config.vis == "auto":
        config.vis = "viewer" if sys.stdout.isatty() else "none"
    _check_max_runtime(config.max_runtime)
    if config.resume:
        _continue_newest_run(config)
    config.set_timestamp()
    return config


def _check_max_runtime(max_runtime) -> None:
    from cpast_studio.utils.durations import parse_duration

    if max_runtime is None:
        return
    try:
        seconds = parse_duration(max_runtime)
    except ValueError as error:
        raise CpastUserError(f"--max-runtime: {error}") from None
    if seconds <= 0:
        raise CpastUserError(f"--max-runtime must be positive, got {max_runtime}")


def _continue_newest_run(config: TrainerConfig) -> None:
    """--resume: train on in the newest run of this method and data (its folder and checkpoint)."""
    from cpast_studio.engine.resume import find_run_to_resume

    if config.load_dir is not None:
        raise CpastUserError("--resume finds the checkpoint itself: give --resume or --load-dir, not both")
    run = find_run_to_resume(config)
    if run is None:
        print(f"--resume: no earlier run of {config.method_name} on {config.data} under "
              f"{config.get_base_dir().parent}: starting a new one")
        return
    config.timestamp, config.load_dir = run.name, run / "nerfstudio_models"
    print(f"Resuming {run}")


def train(config: TrainerConfig) -> None:
    from cpast_studio.engine import distributed  # imports torch: not for --help

    config = prepare_config(config)
    if config.machine.num_devices > 1 or distributed.launched_by_torchrun():
        distributed.launch(config, train_one_process)
    else:
        train_one_process(config)


def train_one_process(config: TrainerConfig) -> None:
    trainer = config.setup()
    trainer.setup()
    if trainer.is_main:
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
