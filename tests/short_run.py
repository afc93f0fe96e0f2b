"""`ns-train cpast-fast` shrunk to a short CPU run (about 0.1 s a step on 2 cores): what the
tests that train end to end run."""

import os
import subprocess
import sys
from pathlib import Path


def shrunk_cpast_fast(steps: int) -> list:
    """cpast-fast's losses and model, smaller; the cosine anneal ends a quarter into the run."""
    return [str(flag) for flag in (
        "--pipeline.datamanager.train-num-rays-per-batch", 256, "--pipeline.model.num-samples", 16,
        "--pipeline.model.num-importance", 16, "--pipeline.model.num-upsample-steps", 1,
        "--pipeline.model.num-background-samples", 8, "--pipeline.model.sdf-field.hash-num-levels", 8,
        "--pipeline.model.sdf-field.hash-log2-size", 14, "--pipeline.model.sdf-field.hash-max-resolution", 128,
        "--pipeline.model.geometry-loss-num-points", 1024, "--pipeline.model.free-space-loss-num-samples", 1024,
        "--pipeline.model.cos-anneal-end", steps // 4,
    )]


def train_shrunk(data: Path, runs: Path, name: str, steps: int, mesh_resolution: int) -> Path:
    """Trains cpast-fast shrunk on the workspace `data` for `steps` with the mesh at the end;
    returns the run folder (runs/name/cpast-fast/run)."""
    command = [str(Path(sys.executable).parent / "ns-train"), "cpast-fast", "--data", str(data), "--output-dir", str(runs),
               "--experiment-name", name, "--timestamp", "run", "--vis", "none", "--machine.device-type", "cpu",
               "--max-num-iterations", str(steps), "--steps-per-log", "10", "--steps-per-save", str(10 * steps),
               "--steps-per-eval-batch", "0", "--mesh-resolution", str(mesh_resolution), *shrunk_cpast_fast(steps)]
    result = subprocess.run(command, capture_output=True, text=True, timeout=1800,
                            env={**os.environ, "PYTHONWARNINGS": "ignore"})
    assert result.returncode == 0, result.stderr[-3000:]
    return runs / name / "cpast-fast" / "run"
