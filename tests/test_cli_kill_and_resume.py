"""SIGKILL at any moment leaves the last checkpoint loadable, and --load-dir then finishes with
exactly the result of an uninterrupted run (fixed seed, deterministic kernels)."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.slow  # kills and resumes ns-train: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
STEPS = 8
TINY_RUN = (
    "neus-w-fast", "--data", DEMO, "--experiment-name", "kill", "--max-num-iterations", STEPS, "--vis", "none",
    "--machine.device-type", "cpu", "--steps-per-save", 1, "--mesh-resolution", 0, "--steps-per-eval-batch", 0,
    "--pipeline.datamanager.train-num-rays-per-batch", 64, "--pipeline.datamanager.dataparser.max-image-size", 48,
    "--pipeline.model.num-samples", 16, "--pipeline.model.num-importance", 8,
)


def ns_train(output_dir: Path, timestamp: str, *extra) -> subprocess.Popen:
    command = [str(Path(sys.executable).parent / "ns-train"), *map(str, TINY_RUN), "--output-dir", str(output_dir), "--timestamp", timestamp, *map(str, extra)]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env={**os.environ, "PYTHONWARNINGS": "ignore"})


def finish(process: subprocess.Popen) -> None:
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr.decode()


def final_weights(run: Path) -> dict:
    return torch.load(run / "nerfstudio_models" / f"step-{STEPS - 1:09d}.ckpt", weights_only=False)["pipeline"]


def kill_after_checkpoint(checkpoints: Path, process: subprocess.Popen, after_step: int, delay: float) -> None:
    """SIGKILL `delay` seconds after the checkpoint of `after_step` appeared (so mid-step or
    mid-write, as it falls)."""
    deadline = time.monotonic() + 240
    while not any(int(p.stem[5:]) >= after_step for p in checkpoints.glob("step-*.ckpt")):
        assert process.poll() is None and time.monotonic() < deadline, "training ended before the kill"
        time.sleep(0.02)
    time.sleep(delay)
    process.send_signal(signal.SIGKILL)
    process.wait(timeout=30)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    output_dir = tmp_path_factory.mktemp("straight")
    finish(ns_train(output_dir, "straight"))
    return output_dir / "kill" / "neus-w-fast" / "straight"


@pytest.mark.parametrize("delay", [0.0, 0.1])
def test_sigkill_then_resume_gives_the_uninterrupted_result(straight_run, tmp_path, delay):
    killed = ns_train(tmp_path, "killed")
    run = tmp_path / "kill" / "neus-w-fast"
    kill_after_checkpoint(run / "killed" / "nerfstudio_models", killed, after_step=3, delay=delay)
    assert killed.returncode == -signal.SIGKILL
    left = sorted(p.name for p in (run / "killed" / "nerfstudio_models").glob("step-*.ckpt"))
    assert left and int(left[-1][5:14]) < STEPS - 1
    resumed = ns_train(tmp_path, "resumed", "--load-dir", run / "killed" / "nerfstudio_models")
    finish(resumed)
    reference, result = final_weights(straight_run), final_weights(run / "resumed")
    assert reference.keys() == result.keys()
    for name in reference:
        assert torch.equal(reference[name], result[name]), name
