"""Checkpoints are written atomically and found by step."""

import pytest
import torch

from cpast_studio.engine.checkpoints import find_checkpoint, load_checkpoint, save_checkpoint
from cpast_studio.utils.errors import CpastUserError


def test_save_find_and_load(tmp_path):
    for step in (10, 20):
        save_checkpoint(tmp_path, step, {"step": step, "pipeline": {"w": torch.ones(2) * step}}, keep_only_latest=False)
    assert find_checkpoint(tmp_path).name == "step-000000020.ckpt"
    assert find_checkpoint(tmp_path, 10).name == "step-000000010.ckpt"
    payload = load_checkpoint(find_checkpoint(tmp_path, 10), torch.device("cpu"))
    assert payload["pipeline"]["w"].tolist() == [10.0, 10.0]
    assert not list(tmp_path.glob("*.tmp"))


def test_keep_only_latest_removes_older(tmp_path):
    for step in (1, 2, 3):
        save_checkpoint(tmp_path, step, {"step": step, "pipeline": {}}, keep_only_latest=True)
    assert [p.name for p in tmp_path.glob("step-*.ckpt")] == ["step-000000003.ckpt"]


def test_corrupt_checkpoint_is_a_user_error(tmp_path):
    (tmp_path / "step-000000005.ckpt").write_bytes(b"not a checkpoint")
    with pytest.raises(CpastUserError, match="step-000000005.ckpt"):
        load_checkpoint(find_checkpoint(tmp_path), torch.device("cpu"))
    with pytest.raises(CpastUserError, match="no checkpoint"):
        find_checkpoint(tmp_path / "missing")


def test_a_write_killed_halfway_leaves_the_previous_checkpoint_and_is_cleaned_up(tmp_path, monkeypatch):
    save_checkpoint(tmp_path, 1, {"step": 1, "pipeline": {"w": torch.ones(3)}}, keep_only_latest=True)
    (tmp_path / ".step-killed.tmp").write_bytes(b"half a checkpoint from a SIGKILLed run")

    def crash_mid_write(payload, file):
        file.write(b"partial")
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(torch, "save", crash_mid_write)
    with pytest.raises(OSError):
        save_checkpoint(tmp_path, 2, {"step": 2, "pipeline": {"w": torch.zeros(3)}}, keep_only_latest=True)
    monkeypatch.undo()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step-000000001.ckpt"]
    assert load_checkpoint(find_checkpoint(tmp_path), torch.device("cpu"))["pipeline"]["w"].tolist() == [1.0] * 3
