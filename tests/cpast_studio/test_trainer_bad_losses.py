"""A NaN or infinite loss or gradient skips its step; repeated ones stop training and keep the last good checkpoint."""

import copy
import json
from pathlib import Path

import cv2  # noqa: F401  (before anything imports pycolmap)
import pytest
import torch

from cpast_studio.scripts.train import prepare_config
from cpast_studio.utils.errors import CpastUserError
from method_configs import neus_w_fast

pytestmark = pytest.mark.slow  # trains through runs of NaN losses: not in the fast subset (docs/dependencies.md)

DEMO = Path(__file__).resolve().parents[2] / "examples" / "theater"


def tiny_trainer(output_dir: Path, steps: int, **trainer_options):
    config = copy.deepcopy(neus_w_fast.config)
    config.data, config.output_dir, config.timestamp = DEMO, output_dir, "run"
    config.max_num_iterations, config.mesh_resolution, config.vis = steps, 0, "none"
    config.steps_per_save, config.steps_per_log, config.steps_per_eval_batch = 2, 1, 0
    config.machine.device_type = "cpu"
    config.pipeline.datamanager.train_num_rays_per_batch = 32
    config.pipeline.datamanager.dataparser.max_image_size = 48
    for name, value in trainer_options.items():
        setattr(config, name, value)
    trainer = prepare_config(config).setup()
    trainer.setup()
    return trainer


def poison_losses(trainer, bad_steps):
    """Make the total loss NaN at `bad_steps` (a diverging batch)."""
    get_loss = trainer.pipeline.get_train_loss_dict

    def get_train_loss_dict(step):
        outputs, losses, metrics = get_loss(step)
        if step in bad_steps:
            losses = {**losses, "rgb_loss": losses["rgb_loss"] * float("nan")}
        return outputs, losses, metrics

    trainer.pipeline.get_train_loss_dict = get_train_loss_dict


def parameters(trainer):
    return {name: value.detach().clone() for name, value in trainer.pipeline.named_parameters()}


def adam_steps(trainer):
    return [float(state["step"]) for optimizer in trainer.optimizers.optimizers.values() for state in optimizer.state.values()]


def test_a_nan_loss_skips_the_step_without_touching_the_weights(tmp_path):
    trainer = tiny_trainer(tmp_path, steps=4)
    poison_losses(trainer, bad_steps={1})
    trainer.train_iteration(0)
    before, steps_before = parameters(trainer), adam_steps(trainer)
    assert trainer.train_iteration(1)["skipped"].item() == 1.0
    after = parameters(trainer)
    assert all(torch.equal(before[name], after[name]) for name in before)
    assert adam_steps(trainer) == steps_before == [1.0] * len(steps_before)  # Adam's bias correction does not count it
    trainer.train()
    logged = [json.loads(line)["step"] for line in (trainer.base_dir / "metrics.jsonl").read_text().splitlines()]
    assert logged == [0, 2, 3]


def test_a_finite_loss_with_a_nan_gradient_skips_the_step_too(tmp_path):
    trainer = tiny_trainer(tmp_path, steps=2)
    get_loss = trainer.pipeline.get_train_loss_dict
    some_weight = next(trainer.pipeline.parameters())

    def get_train_loss_dict(step):  # sqrt(0) is 0, its derivative infinite: 0 x inf is a NaN gradient
        outputs, losses, metrics = get_loss(step)
        return outputs, {**losses, "tangent": torch.sqrt(0.0 * some_weight.sum())}, metrics

    trainer.pipeline.get_train_loss_dict = get_train_loss_dict
    before = parameters(trainer)
    values = trainer.train_iteration(0)
    assert torch.isfinite(values["loss"]) and values["skipped"].item() == 1.0
    after = parameters(trainer)
    assert all(torch.equal(before[name], after[name]) for name in before)


def test_repeated_nan_losses_stop_training_and_keep_the_last_good_checkpoint(tmp_path):
    trainer = tiny_trainer(tmp_path, steps=20, max_bad_steps=3)
    poison_losses(trainer, bad_steps=set(range(5, 20)))
    with pytest.raises(CpastUserError, match="diverged: NaN or infinite loss or gradient 3 steps in a row"):
        trainer.train()
    checkpoints = sorted(p.name for p in trainer.checkpoint_dir.glob("*.ckpt"))
    assert checkpoints == ["step-000000004.ckpt"]
    payload = torch.load(trainer.checkpoint_dir / checkpoints[0], weights_only=False)
    assert all(torch.isfinite(value).all() for value in payload["pipeline"].values() if value.is_floating_point())


def test_a_run_of_nan_losses_between_two_reads_still_stops_training(tmp_path):
    trainer = tiny_trainer(tmp_path, steps=20, max_bad_steps=3, steps_per_log=5, steps_per_save=100)
    poison_losses(trainer, bad_steps={6, 7, 8})  # healthy again at step 9; the next read is at step 10
    with pytest.raises(CpastUserError, match="3 steps in a row \\(up to step 10\\)"):
        trainer.train()


def test_a_shorter_run_of_nan_losses_is_reported_and_training_goes_on(tmp_path, capsys):
    trainer = tiny_trainer(tmp_path, steps=12, max_bad_steps=3, steps_per_log=5, steps_per_save=100)
    poison_losses(trainer, bad_steps={6, 7})
    trainer.train()
    assert "up to step 10: 2 step(s) with a NaN or infinite loss or gradient skipped" in capsys.readouterr().err
    logged = [json.loads(line)["step"] for line in (trainer.base_dir / "metrics.jsonl").read_text().splitlines()]
    assert logged == [0, 5, 10, 11]
