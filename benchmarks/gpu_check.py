"""The GPU path in one prepared run (issue 4): on the card at hand, for `cpast` (the paper's
configuration) and `cpast-fast`, with and without mixed precision, on the demo scene:

- host-device syncs per training step, counted by CUDA itself (torch.cuda.set_sync_debug_mode)
  and by cpast_studio.testing.host_reads.HostReads (which also names the line). The step should
  not sync at all, with or without mixed precision (the trainer reads the losses at logged
  steps only, outside `train_iteration`);
- seconds per iteration, rays/s and peak GPU memory;
- that the SDF stays float32 under autocast;
- that a run resumed from a checkpoint halfway repeats the uninterrupted one: the random streams
  it draws from (CPU, pixel sampler and, on a GPU, the device's) are those of the uninterrupted
  run at that step, and its losses and final weights are the same. A second uninterrupted run
  shows how far the device's kernels repeat themselves (bit for bit, with deterministic ones);
  the resumed run must come as close. Exits 1 when it does not.

    python benchmarks/gpu_check.py                # on a CUDA machine, about 3 minutes
    python benchmarks/gpu_check.py --quick        # smoke test anywhere (CPU: no sync counts)

Prints a table and writes benchmarks/results/gpu_check.md (gpu_check_quick.md with --quick).
"""

from __future__ import annotations

import argparse
import sys
import time
import warnings
from pathlib import Path
from typing import Optional

import cv2  # noqa: F401  (before pycolmap: see README, PNG writes hang otherwise)
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import build_trainer, machine  # noqa: E402

from cpast_studio.engine import random_states  # noqa: E402
from cpast_studio.testing.host_reads import HostReads  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
METHODS = ("cpast", "cpast-fast")


def cuda_syncs(step) -> Optional[int]:
    """Syncs CUDA reports during `step()` (each one a warning in sync debug mode "warn"); None
    without CUDA."""
    if not torch.cuda.is_available():
        step()
        return None
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        torch.cuda.set_sync_debug_mode("warn")
        try:
            step()
        finally:
            torch.cuda.set_sync_debug_mode("default")
    return sum("synchroniz" in str(warning.message) for warning in caught)


def sdf_dtype(trainer) -> torch.dtype:
    """The SDF's dtype under the trainer's autocast."""
    model = trainer.pipeline.model
    positions = torch.zeros(8, 3, device=trainer.device)
    with torch.autocast(trainer.device.type, enabled=trainer.uses_mixed_precision):
        return model.field.sdf(positions).dtype


def check(method: str, mixed_precision: bool, steps: int, work_dir: Path, quick: bool) -> dict:
    rays = 64 if quick else 0  # 0: the method's own (2048 for cpast, as the paper)
    trainer = build_trainer(method, work_dir / f"{method}-{int(mixed_precision)}", rays, quick, steps + 10, mixed_precision)
    for step in range(3):  # warm-up: allocations, kernel selection
        trainer.train_iteration(step)
    with HostReads() as reads:
        syncs = cuda_syncs(lambda: trainer.train_iteration(3))
    cuda = trainer.device.type == "cuda"
    if cuda:
        torch.cuda.synchronize()
        torch.cuda.reset_peak_memory_stats()
    started = time.perf_counter()
    for step in range(4, 4 + steps):
        trainer.train_iteration(step)
    if cuda:
        torch.cuda.synchronize()
    seconds = (time.perf_counter() - started) / steps
    return {
        "method": method, "mixed_precision": mixed_precision, "rays": trainer.config.pipeline.datamanager.train_num_rays_per_batch,
        "seconds_per_iteration": seconds, "cuda_syncs_per_step": syncs, "host_reads": dict(reads.places),
        "peak_gpu_gb": torch.cuda.max_memory_allocated() / 2**30 if cuda else 0.0, "sdf_dtype": str(sdf_dtype(trainer)),
    }


def train_steps(trainer, first: int, stop: int) -> list:
    """Losses of steps first .. stop - 1 (read once, at the end)."""
    return torch.stack([trainer.train_iteration(step)["loss"] for step in range(first, stop)]).tolist()


def largest_difference(weights: dict, other: dict) -> float:
    return max(float((weights[name].double() - other[name].double()).abs().max()) for name in weights)


def resume_check(method: str, steps: int, work_dir: Path, quick: bool) -> dict:
    """An uninterrupted run of `steps` steps, a second one, and one stopped after half of them,
    saved and resumed from its checkpoint in a new trainer (as --load-dir). Each trainer is set
    up (seeding the global generators) just before it trains."""
    rays, half = (64 if quick else 0), steps // 2

    def trainer(name: str, load_dir: Optional[Path] = None):
        return build_trainer(method, work_dir / "resume" / name, rays, quick, steps, load_dir=load_dir)

    def streams(trainer) -> dict:  # the random states its next step draws from
        return random_states.capture(trainer.pipeline.datamanager.generator, trainer.device)

    straight = trainer("straight")
    straight_losses = train_steps(straight, 0, half)
    straight_streams = streams(straight)
    straight_losses += train_steps(straight, half, steps)
    repeat = trainer("repeat")
    repeat_losses = train_steps(repeat, 0, steps)
    first_half = trainer("first-half")
    train_steps(first_half, 0, half)
    first_half.save_checkpoint(half - 1)
    resumed = trainer("resumed", load_dir=first_half.checkpoint_dir)
    assert resumed.start_step == half, resumed.start_step
    resumed_streams = streams(resumed)
    resumed_losses = train_steps(resumed, half, steps)
    weights = straight.pipeline.state_dict()
    floor = {"loss": max(abs(a - b) for a, b in zip(straight_losses[half:], repeat_losses[half:])),
             "weight": largest_difference(weights, repeat.pipeline.state_dict())}
    found = {"loss": max(abs(a - b) for a, b in zip(straight_losses[half:], resumed_losses)),
             "weight": largest_difference(weights, resumed.pipeline.state_dict())}
    same_streams = straight_streams.keys() == resumed_streams.keys() and all(
        torch.equal(straight_streams[key], resumed_streams[key]) for key in straight_streams)
    return {"method": method, "steps": steps, "resumed_at": half, "streams": sorted(straight_streams),
            "same_streams": same_streams, "repeat": floor, "resumed": found,
            "repeats": same_streams and all(found[key] <= 10 * floor[key] for key in found)}


def resume_table(rows: list) -> str:
    lines = ["", "| method | steps, resumed at | streams restored | same streams | repeat vs straight: max loss / weight difference "
             "| resumed vs straight: max loss / weight difference | resumed run repeats the uninterrupted one |",
             "|---|---|---|---|---|---|---|"]
    for row in rows:
        lines.append(f"| {row['method']} | {row['steps']}, {row['resumed_at']} | {', '.join(row['streams'])} "
                     f"| {'yes' if row['same_streams'] else 'NO'} | {row['repeat']['loss']:.3g} / {row['repeat']['weight']:.3g} "
                     f"| {row['resumed']['loss']:.3g} / {row['resumed']['weight']:.3g} | {'yes' if row['repeats'] else 'NO'} |")
    return "\n".join(lines) + "\n"


def table(rows: list, device: str) -> str:
    lines = [
        f"# GPU path check: {device}", "",
        "| method | mixed precision | rays/batch | s/iteration | rays/s | CUDA syncs/step | reads seen (op, line) | peak GPU GB | SDF dtype |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows:
        reads = "; ".join(f"{op} at {place} x{count}" for (op, place), count in row["host_reads"].items()) or "none"
        lines.append(
            f"| {row['method']} | {'yes' if row['mixed_precision'] else 'no'} | {row['rays']} | {row['seconds_per_iteration']:.4f} "
            f"| {row['rays'] / row['seconds_per_iteration']:,.0f} | {'n/a' if row['cuda_syncs_per_step'] is None else row['cuda_syncs_per_step']} | {reads} "
            f"| {row['peak_gpu_gb']:.2f} | {row['sdf_dtype']} |"
        )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=50, help="timed steps per configuration")
    parser.add_argument("--quick", action="store_true", help="small images and few steps: a smoke test of the script")
    parser.add_argument("--resume-steps", type=int, default=20, help="steps of the resume check (resumed halfway)")
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/cpast_gpu_check"))
    args = parser.parse_args()
    steps = 2 if args.quick else args.steps
    device = torch.cuda.get_device_name() if torch.cuda.is_available() else f"CPU ({machine()['cpu']})"
    rows = []
    for method in METHODS:
        for mixed_precision in (False, True):
            rows.append(check(method, mixed_precision, steps, args.work_dir, args.quick))
            print(f"{method}, mixed precision {mixed_precision}: {rows[-1]['seconds_per_iteration']:.4f} s/it", flush=True)
    resumes = [resume_check("cpast-fast", 4 if args.quick else args.resume_steps, args.work_dir, args.quick)]
    text = table(rows, f"{device}, torch {torch.__version__}") + resume_table(resumes)
    print(text)
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / ("gpu_check_quick.md" if args.quick else "gpu_check.md")
    path.write_text(text, encoding="utf-8")
    print(f"wrote {path}")
    if not all(row["repeats"] for row in resumes):
        sys.exit("the resumed run does not repeat the uninterrupted one (table above)")


if __name__ == "__main__":
    main()
