"""A training step queues its work without waiting on the device; the loop reads the losses back
once per logged step."""

import cv2  # noqa: F401  (before anything imports pycolmap)
import torch

from cpast_studio.engine import trainer as trainer_module
from cpast_studio.testing.host_reads import HostReads
from test_trainer_bad_losses import tiny_trainer


def test_a_training_step_reads_nothing_from_the_device(tmp_path):
    trainer = tiny_trainer(tmp_path, steps=3)
    trainer.train_iteration(0)
    with HostReads() as reads:
        values = trainer.train_iteration(1)
    assert not reads.places, dict(reads.places)  # no .item(), float(), `if tensor` or mask indexing, the optimizer's step included
    assert {"loss", "rgb_loss", "eikonal_loss", "skipped"} <= set(values)
    assert all(isinstance(value, torch.Tensor) and value.shape == () for value in values.values())


def test_training_reads_from_the_device_once_per_logged_step(tmp_path):
    trainer = tiny_trainer(tmp_path, steps=12, steps_per_log=5, steps_per_save=100)
    with HostReads() as reads:
        trainer.train()
    (op, place), = reads.places  # one place in the loop reads from the device: `read_scalars`
    assert op == "tolist" and place.startswith(trainer_module.__file__)
    assert reads.places[(op, place)] == 4  # at steps 0, 5, 10 and the last, 11: losses, metrics and skip counts in one copy


def test_seeding_turns_deterministic_algorithms_on_and_off():
    """seed_everything sets torch's flag through a private call (why: its comment): a torch
    without it fails here, not silently in a resumed run."""
    try:
        trainer_module.seed_everything(0, deterministic=True)
        assert torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()
        trainer_module.seed_everything(0, deterministic=False)
        assert not torch.are_deterministic_algorithms_enabled()
    finally:
        torch.use_deterministic_algorithms(False)
