"""A training step queues its work without waiting on the device: one read back, after backward."""

import cv2  # noqa: F401  (before anything imports pycolmap)

from cpast_studio.engine import trainer as trainer_module
from cpast_studio.utils.host_reads import HostReads
from test_trainer_bad_losses import tiny_trainer


def test_a_training_step_reads_from_the_device_once(tmp_path, monkeypatch):
    trainer = tiny_trainer(tmp_path, steps=3)
    trainer.train_iteration(0)
    reads_of_scalars = []
    read_scalars = trainer_module.read_scalars
    monkeypatch.setattr(trainer_module, "read_scalars", lambda tensors: reads_of_scalars.append(len(tensors)) or read_scalars(tensors))
    with HostReads() as reads:
        values = trainer.train_iteration(1)
    assert not reads.places, dict(reads.places)  # no .item(), float(), `if tensor` or mask indexing
    assert len(reads_of_scalars) == 1  # the losses and metrics, all in one copy
    assert {"loss", "rgb_loss", "eikonal_loss"} <= set(values) and all(isinstance(value, float) for value in values.values())
