"""Stopping a run and going on with it: SIGTERM or Ctrl-C save the step reached and exit 143 /
130 in one line; SIGKILL at any moment leaves the last checkpoint loadable; --max-runtime stops
in time; and --resume or --load-dir then finish with exactly the result of an uninterrupted run
(fixed seed, deterministic kernels)."""

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from cpast_studio.engine.checkpoints import load_checkpoint

pytestmark = pytest.mark.slow  # stops and resumes ns-train: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
STEPS = 8
TINY_RUN = (
    "neus-w-fast", "--data", DEMO, "--experiment-name", "kill", "--max-num-iterations", STEPS, "--vis", "none",
    "--machine.device-type", "cpu", "--mesh-resolution", 0, "--steps-per-eval-batch", 0, "--steps-per-log", 1,
    "--pipeline.datamanager.train-num-rays-per-batch", 64, "--pipeline.datamanager.dataparser.max-image-size", 48,
    "--pipeline.model.num-samples", 16, "--pipeline.model.num-importance", 8,
)
STACK_DUMP = "*** SIGTERM"  # glog's failure-signal handler (pycolmap's) begins its dump so


def ns_train(output_dir: Path, timestamp: str, *extra, run=TINY_RUN) -> subprocess.Popen:
    command = [str(Path(sys.executable).parent / "ns-train"), *map(str, run), "--output-dir", str(output_dir), "--timestamp", timestamp, *map(str, extra)]
    return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})


def finish(process: subprocess.Popen) -> str:
    _, stderr = process.communicate(timeout=300)
    assert process.returncode == 0, stderr
    return stderr


def final_weights(run: Path) -> dict:
    return torch.load(run / "nerfstudio_models" / f"step-{STEPS - 1:09d}.ckpt", weights_only=False)["pipeline"]


def assert_same_weights(reference: dict, result: dict) -> None:
    assert reference.keys() == result.keys()
    for name in reference:
        assert torch.equal(reference[name], result[name]), name


def logged_steps(run: Path) -> list:
    metrics = run / "metrics.jsonl"
    return [json.loads(line)["step"] for line in metrics.read_text().splitlines()] if metrics.is_file() else []


def wait_for_step(run: Path, process: subprocess.Popen, step: int) -> None:
    deadline = time.monotonic() + 240
    while not any(logged >= step for logged in logged_steps(run)):
        assert process.poll() is None and time.monotonic() < deadline, "training ended before the signal"
        time.sleep(0.02)


def stop_lines(stderr: str) -> list:
    """What the command said besides its progress bars (tqdm's '<percent>%|')."""
    return [line for line in stderr.replace("\r", "\n").splitlines() if line.strip() and not re.search(r"\d+%\|", line)]


def kill_while(checkpoints: Path, process: subprocess.Popen, after_step: int, writing: bool) -> list:
    """SIGKILL once the checkpoint of `after_step` is on disk, at a moment when a checkpoint is
    being written (its temporary .step-*.tmp file is there) or, with writing=False, when none
    is; the process is frozen (SIGSTOP) and the folder looked at again before the kill, so the
    kill is known to land there. Returns the folder's file names at the kill."""
    deadline = time.monotonic() + 240
    while True:
        assert process.poll() is None and time.monotonic() < deadline, "training ended before the kill"
        saved = any(int(p.stem[5:]) >= after_step for p in checkpoints.glob("step-*.ckpt"))
        if saved and any(checkpoints.glob(".step-*.tmp")) == writing:
            process.send_signal(signal.SIGSTOP)
            names = sorted(p.name for p in checkpoints.iterdir())
            if any(name.endswith(".tmp") for name in names) == writing:
                process.send_signal(signal.SIGKILL)
                process.wait(timeout=30)
                return names
            process.send_signal(signal.SIGCONT)  # the write began or ended meanwhile: the next moment
        time.sleep(0.001)


@pytest.fixture(scope="module")
def straight_run(tmp_path_factory):
    output_dir = tmp_path_factory.mktemp("straight")
    finish(ns_train(output_dir, "straight"))
    return output_dir / "kill" / "neus-w-fast" / "straight"


def test_sigterm_saves_the_step_reached_and_resume_gives_the_uninterrupted_result(straight_run, tmp_path):
    stopped = ns_train(tmp_path, "stopped")
    run = tmp_path / "kill" / "neus-w-fast" / "stopped"
    wait_for_step(run, stopped, 3)
    stopped.send_signal(signal.SIGTERM)
    _, stderr = stopped.communicate(timeout=60)
    assert stopped.returncode == 143, stderr
    assert STACK_DUMP not in stderr and "Traceback" not in stderr
    [line] = stop_lines(stderr)  # one line besides the progress bars
    reached = max(logged_steps(run))
    checkpoint = run / "nerfstudio_models" / f"step-{reached:09d}.ckpt"
    assert line.startswith(f"Stopped by SIGTERM after step {reached} of {STEPS}: saved {checkpoint}; resume with: ns-train ")
    assert line.endswith(" --resume")
    assert torch.load(checkpoint, weights_only=False)["step"] == reached < STEPS - 1
    resumed = ns_train(tmp_path, "ignored-by-resume", "--resume")
    finish(resumed)
    assert sorted(set(logged_steps(run))) == list(range(STEPS))  # the same run folder, continued
    assert_same_weights(final_weights(straight_run), final_weights(run))


def test_ctrl_c_then_another_signal_during_the_save_still_saves(tmp_path):
    stopped = ns_train(tmp_path, "stopped")
    run = tmp_path / "kill" / "neus-w-fast" / "stopped"
    wait_for_step(run, stopped, 2)
    stopped.send_signal(signal.SIGINT)
    time.sleep(0.05)
    stopped.send_signal(signal.SIGTERM)
    _, stderr = stopped.communicate(timeout=60)
    assert stopped.returncode == 130, stderr
    assert STACK_DUMP not in stderr and "Traceback" not in stderr
    [checkpoint] = (run / "nerfstudio_models").glob("step-*.ckpt")
    assert torch.load(checkpoint, weights_only=False)["step"] == max(logged_steps(run))


def test_max_runtime_stops_in_time_and_a_run_of_days_is_warned_of(tmp_path):
    budget = 30.0  # the data loading counts; the warning needs 4 steps after it
    long_run = [*TINY_RUN[:TINY_RUN.index("--max-num-iterations") + 1], 10**8, *TINY_RUN[TINY_RUN.index("--max-num-iterations") + 2:]]
    began = time.monotonic()
    stderr = finish(ns_train(tmp_path, "budget", "--max-runtime", f"{budget:.0f}s", run=long_run))
    took = time.monotonic() - began
    run = tmp_path / "kill" / "neus-w-fast" / "budget"
    said = stop_lines(stderr)
    assert any(line.startswith("warning: at ") and "steps left take about" in line and "days" in line for line in said), said
    reached = max(logged_steps(run))
    assert said[-1].startswith(f"Stopped by the time budget (--max-runtime) after step {reached} of 100,000,000"[:60])
    assert (run / "nerfstudio_models" / f"step-{reached:09d}.ckpt").is_file() and not (run / "mesh.ply").exists()
    assert took < budget + 10  # the budget counts from the start (the data loading too); the rest is Python's start-up


@pytest.mark.parametrize("writing", [True, False], ids=["inside-a-checkpoint-write", "between-writes"])
def test_sigkill_then_resume_gives_the_uninterrupted_result(straight_run, tmp_path, writing):
    killed = ns_train(tmp_path, "killed", "--steps-per-save", 1)
    checkpoints = tmp_path / "kill" / "neus-w-fast" / "killed" / "nerfstudio_models"
    at_kill = kill_while(checkpoints, killed, after_step=3, writing=writing)
    assert killed.returncode == -signal.SIGKILL
    left = sorted(p.name for p in checkpoints.iterdir())
    assert left == at_kill  # a dead write leaves its temporary file, and nothing else changed
    latest = max(name for name in left if name.startswith("step-"))  # the last one written whole
    assert load_checkpoint(checkpoints / latest, torch.device("cpu"))["step"] == int(latest[5:14]) < STEPS - 1
    resumed = ns_train(tmp_path, "resumed", "--load-dir", checkpoints)
    finish(resumed)
    assert_same_weights(final_weights(straight_run), final_weights(tmp_path / "kill" / "neus-w-fast" / "resumed"))
