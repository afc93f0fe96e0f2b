"""Checkpoints are written atomically and found by step."""

import os
import signal
import subprocess
import sys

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


class FailingFile:
    """The checkpoint's open file, failing (disk full) in the write that reaches `limit` bytes,
    after its first part; notes what was on disk at that moment."""

    def __init__(self, file, limit: int, directory):
        self.file, self.limit, self.directory, self.written, self.on_disk_at_failure = file, limit, directory, 0, None

    def write(self, data) -> int:
        if self.written + len(data) > self.limit:
            self.file.write(bytes(data)[: self.limit - self.written])
            self.file.flush()
            self.on_disk_at_failure = {p.name: p.stat().st_size for p in self.directory.iterdir()}
            raise OSError(28, "No space left on device")
        self.written += len(data)
        return self.file.write(data)

    def __getattr__(self, name):
        return getattr(self.file, name)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        return self.file.__exit__(*exc)


def test_a_write_that_fails_halfway_leaves_the_previous_checkpoint_and_no_temporary(tmp_path, monkeypatch):
    """torch.save itself writes 4 MB into the temporary file and fails halfway: the target was
    never there, the previous checkpoint still loads, and the temporary file is removed."""
    save_checkpoint(tmp_path, 1, {"step": 1, "pipeline": {"w": torch.ones(3)}}, keep_only_latest=True)
    files = []
    real_fdopen = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda *args: files.append(FailingFile(real_fdopen(*args), 2 * 2**20, tmp_path)) or files[-1])
    with pytest.raises((OSError, RuntimeError)):  # torch's zip writer then fails to close: RuntimeError
        save_checkpoint(tmp_path, 2, {"step": 2, "pipeline": {"w": torch.zeros(2**20)}}, keep_only_latest=True)
    monkeypatch.undo()
    [file] = files
    [temporary] = [name for name in file.on_disk_at_failure if name.endswith(".tmp")]
    assert temporary.startswith(".step-") and file.on_disk_at_failure[temporary] == 2 * 2**20  # halfway through the write
    assert "step-000000002.ckpt" not in file.on_disk_at_failure
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step-000000001.ckpt"]
    assert load_checkpoint(find_checkpoint(tmp_path), torch.device("cpu"))["pipeline"]["w"].tolist() == [1.0] * 3


SAVE_THEN_HANG = """
import pathlib, sys, time
import torch
from cpast_studio.engine.checkpoints import save_checkpoint

class Hang:  # pickled by torch.save, its temporary file open: says so and waits for the kill
    def __reduce__(self):
        print("writing", flush=True)
        time.sleep(600)

directory = pathlib.Path(sys.argv[1])
save_checkpoint(directory, 1, {"step": 1, "pipeline": {"w": torch.ones(3)}}, keep_only_latest=True)
save_checkpoint(directory, 2, {"step": 2, "pipeline": {"w": torch.zeros(3)}, "hang": Hang()}, keep_only_latest=True)
"""


def test_sigkill_inside_the_write_leaves_the_previous_checkpoint_and_the_next_save_cleans_up(tmp_path):
    """A process killed while torch.save writes step 2 (its temporary file on disk, the kill
    while it is there): step 1 is still the checkpoint found and it loads; the next save removes
    the dead write's temporary file."""
    child = subprocess.Popen([sys.executable, "-c", SAVE_THEN_HANG, str(tmp_path)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline() == "writing\n"
        [temporary] = tmp_path.glob(".step-*.tmp")  # the write under way
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
    assert temporary.is_file() and sorted(p.name for p in tmp_path.iterdir()) == sorted([temporary.name, "step-000000001.ckpt"])
    payload = load_checkpoint(find_checkpoint(tmp_path), torch.device("cpu"))
    assert payload["step"] == 1 and payload["pipeline"]["w"].tolist() == [1.0] * 3
    save_checkpoint(tmp_path, 3, {"step": 3, "pipeline": {}}, keep_only_latest=True)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["step-000000003.ckpt"]
