"""Data-parallel training on 2 CPU processes over gloo (spawned by ns-train, or by torchrun):
the replicas stay in sync, each draws its own rays, the checkpoint resumes in one process, and a
SIGTERM to one replica stops both after the same step, saved, resumable to the same result."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

pytestmark = pytest.mark.slow  # runs ns-train on two processes: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
BIN = Path(sys.executable).parent
TINY_RUN = (
    "neus-w-fast", "--data", DEMO, "--experiment-name", "ddp", "--vis", "none", "--machine.device-type", "cpu",
    "--steps-per-save", 2, "--steps-per-log", 1, "--mesh-resolution", 0, "--steps-per-eval-batch", 0,
    "--pipeline.datamanager.train-num-rays-per-batch", 64, "--pipeline.datamanager.dataparser.max-image-size", 48,
    "--pipeline.model.num-samples", 16, "--pipeline.model.num-importance", 8,
)


def run(command, *args):
    result = subprocess.run([*map(str, command), *map(str, TINY_RUN), *map(str, args)], capture_output=True, text=True,
                            cwd=REPO, timeout=300, env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 0, result.stderr[-3000:]
    return result


def metrics(run_dir: Path):
    return [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


def losses_by_step(run_dir: Path):
    return {m["step"]: m["loss"] for m in metrics(run_dir) if "loss" in m}


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    output = tmp_path_factory.mktemp("runs")
    run([BIN / "ns-train"], "--output-dir", output, "--timestamp", "single", "--max-num-iterations", 4)
    run([BIN / "ns-train"], "--output-dir", output, "--timestamp", "two", "--max-num-iterations", 4, "--machine.num-devices", 2)
    return output / "ddp" / "neus-w-fast"


def test_two_processes_stay_in_sync_and_log_once(runs):
    two = runs / "two"
    assert sorted(losses_by_step(two)) == [0, 1, 2, 3]
    assert len([m for m in metrics(two) if "loss" in m]) == 4  # rank 0 alone writes
    checksums = [m["replica_weight_checksums"] for m in metrics(two) if "replica_weight_checksums" in m]
    assert [len(c) for c in checksums] == [2, 2] and all(c[0] == c[1] for c in checksums)
    assert sorted(p.name for p in (two / "nerfstudio_models").glob("*.ckpt")) == ["step-000000003.ckpt"]


def test_each_process_draws_its_own_rays(runs):
    # Same seed and the same starting weights: the step-0 loss over both processes' rays equals
    # the single process's (rank 0's rays) only if the second process drew the very same samples.
    single, two = losses_by_step(runs / "single"), losses_by_step(runs / "two")
    assert two[0] != pytest.approx(single[0], rel=1e-6)
    assert two[0] == pytest.approx(single[0], rel=0.5)  # but the same kind of loss


def test_the_checkpoint_resumes_in_a_single_process(runs, tmp_path):
    run([BIN / "ns-train"], "--output-dir", tmp_path, "--timestamp", "resumed", "--max-num-iterations", 6,
        "--load-dir", runs / "two" / "nerfstudio_models")
    resumed = tmp_path / "ddp" / "neus-w-fast" / "resumed"
    assert sorted(losses_by_step(resumed)) == [4, 5]
    payload = torch.load(resumed / "nerfstudio_models" / "step-000000005.ckpt", weights_only=False)
    assert payload["step"] == 5


def test_torchrun_launch_shares_one_run_folder(tmp_path):
    run([BIN / "torchrun", "--standalone", "--nproc-per-node", 2, BIN / "ns-train"], "--output-dir", tmp_path,
        "--max-num-iterations", 2)
    run_dirs = list((tmp_path / "ddp" / "neus-w-fast").iterdir())
    assert len(run_dirs) == 1
    checksums = [m["replica_weight_checksums"] for m in metrics(run_dirs[0]) if "replica_weight_checksums" in m]
    assert checksums and all(len(c) == 2 and c[0] == c[1] for c in checksums)


def test_a_bad_checkpoint_stops_both_processes_with_one_line(tmp_path):
    checkpoints = tmp_path / "nerfstudio_models"
    checkpoints.mkdir()
    (checkpoints / "step-000000001.ckpt").write_bytes(b"")
    result = subprocess.run([str(BIN / "ns-train"), *map(str, TINY_RUN), "--output-dir", str(tmp_path), "--max-num-iterations", "2",
                             "--machine.num-devices", "2", "--load-dir", str(checkpoints)],
                            capture_output=True, text=True, cwd=REPO, timeout=300)
    assert result.returncode == 2, result.stderr[-3000:]
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and "step-000000001.ckpt" in lines[0], result.stderr[-3000:]
    assert "Traceback" not in result.stderr


def replica_pids(launcher: subprocess.Popen) -> list:
    """The replica processes ns-train spawned (not multiprocessing's resource tracker)."""
    children = Path(f"/proc/{launcher.pid}/task/{launcher.pid}/children").read_text().split()
    return [int(pid) for pid in children if "spawn_main" in Path(f"/proc/{pid}/cmdline").read_text()]


def test_sigterm_to_one_replica_stops_both_saved_and_resume_repeats_the_run(tmp_path):
    two = ("--max-num-iterations", 8, "--machine.num-devices", 2, "--steps-per-save", 100)
    run([BIN / "ns-train"], "--output-dir", tmp_path / "straight", "--timestamp", "straight", *two)
    command = [str(BIN / "ns-train"), *map(str, TINY_RUN), "--output-dir", str(tmp_path), "--timestamp", "stopped", *map(str, two)]
    launcher = subprocess.Popen(command, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                                env={**os.environ, "PYTHONWARNINGS": "ignore"})
    stopped = tmp_path / "ddp" / "neus-w-fast" / "stopped"
    deadline = time.monotonic() + 240
    while not (stopped / "metrics.jsonl").is_file() or max(losses_by_step(stopped), default=-1) < 2:
        assert launcher.poll() is None and time.monotonic() < deadline, "training ended before the signal"
        time.sleep(0.02)
    os.kill(replica_pids(launcher)[-1], signal.SIGTERM)
    _, stderr = launcher.communicate(timeout=120)
    assert launcher.returncode == 143, stderr[-3000:]
    assert "Traceback" not in stderr and "*** SIGTERM" not in stderr
    reached = max(losses_by_step(stopped))
    assert f"Stopped by SIGTERM after step {reached} of 8" in stderr and reached < 7
    payload = torch.load(stopped / "nerfstudio_models" / f"step-{reached:09d}.ckpt", weights_only=False)
    assert payload["step"] == reached and len(payload["rng"]["replicas"]) == 2
    run([BIN / "ns-train"], "--output-dir", tmp_path, "--resume", *two)
    reference = torch.load(tmp_path / "straight" / "ddp" / "neus-w-fast" / "straight" / "nerfstudio_models" / "step-000000007.ckpt", weights_only=False)
    result = torch.load(stopped / "nerfstudio_models" / "step-000000007.ckpt", weights_only=False)
    for name, weights in reference["pipeline"].items():
        assert torch.equal(weights, result["pipeline"][name]), name
