"""Speed of training and meshing, side by side in one run:

    python benchmarks/speed.py                  # the real numbers (needs a quiet machine, 22-28 minutes)
    python benchmarks/speed.py --quick          # smoke version (tiny sizes, a minute or two)

1. Training step: `neus-w`, `cpast` and `cpast-fast` at the same rays per batch, iterations
   interleaved round by round (a busy machine slows all three alike): seconds per iteration,
   rays/s, seconds per 1k iterations, and each iteration's cost relative to `cpast`'s.
2. Time to F1: `cpast-fast` with its defaults on the demo scene, its mesh scored every
   --f1-every steps with the ablation's procedure (F1 at 1% of the building's width in the
   scene's evaluation box); training seconds until F1 reaches --target-f1 (the mesh
   evaluations are not counted), plus the seconds of that mesh.
3. Mesh extraction of that trained model at each --mesh-resolutions, each in a fresh process:
   seconds and peak resident memory (VmHWM), also before meshing (model and data);
   --meshes-only measures this part again for the run of the earlier results.

Writes benchmarks/results/speed.md and speed.json (speed_quick.* with --quick).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import cv2  # noqa: F401  (before pycolmap: see README, PNG writes hang otherwise)
import torch
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import RELATIVE_THRESHOLDS, RESULTS, evaluate  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
METHODS = ("neus-w", "cpast", "cpast-fast")


def machine() -> dict:
    cpu = platform.processor() or platform.machine()
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        names = [line.split(":", 1)[1].strip() for line in cpuinfo.read_text().splitlines() if line.startswith("model name")]
        cpu = names[0] if names else cpu
    return {"cpu": cpu, "cores": os.cpu_count(), "torch_threads": torch.get_num_threads(), "torch": torch.__version__,
            "python": platform.python_version(), "load_average": list(os.getloadavg())}


def build_trainer(method: str, output: Path, rays: int, quick: bool, max_steps: int = 0, mixed_precision: bool = False,
                  load_dir: Optional[Path] = None):
    """The method's trainer on the demo scene, set up in this process, writing under output
    (resumed from the checkpoint in load_dir, as --load-dir does)."""
    from cpast_studio.plugins.registry import discover_methods
    from cpast_studio.scripts.train import prepare_config

    config = discover_methods()[method].config
    config.data, config.output_dir, config.timestamp, config.vis = DEMO, output, method, "none"
    config.machine.device_type = "auto"
    config.max_num_iterations = max_steps or config.max_num_iterations
    config.mixed_precision = mixed_precision
    config.load_dir = load_dir
    if rays:
        config.pipeline.datamanager.train_num_rays_per_batch = rays
    if quick:
        config.pipeline.datamanager.dataparser.max_image_size = 64
    trainer = prepare_config(config).setup()
    trainer.setup()
    return trainer


def timed_iteration(trainer, step: int) -> float:
    started = time.perf_counter()
    trainer.train_iteration(step)
    if trainer.device.type == "cuda":
        torch.cuda.synchronize(trainer.device)
    return time.perf_counter() - started


def measure_training(output: Path, rays: int, rounds: int, quick: bool) -> list:
    """Seconds per iteration of each method, rounds interleaved; the first round warms up."""
    trainers = {method: build_trainer(method, output / "step", rays, quick) for method in METHODS}
    per_round = {method: 1 if method != "cpast-fast" or quick else 10 for method in METHODS}
    seconds = {method: [] for method in METHODS}
    for round_index in range(rounds + 1):
        for method, trainer in trainers.items():
            for _ in range(per_round[method]):
                step = len(seconds[method]) + round_index  # any step after warm-up
                elapsed = timed_iteration(trainer, step)
                if round_index > 0:
                    seconds[method].append(elapsed)
    reference = sorted(seconds["cpast"])[len(seconds["cpast"]) // 2]
    rows = []
    for method in METHODS:
        median = sorted(seconds[method])[len(seconds[method]) // 2]
        rows.append({"method": method, "rays_per_batch": rays, "iterations": len(seconds[method]), "seconds_per_iteration": median,
                     "rays_per_second": rays / median, "seconds_per_1k_iterations": 1000 * median, "cost_vs_cpast": median / reference})
    return rows


def time_to_f1(output: Path, target: float, every: int, steps: int, resolution: int, quick: bool) -> dict:
    """Trains cpast-fast with its defaults, scoring its mesh every `every` steps."""
    from cpast_studio.exporter.export_mesh import export_surface_mesh

    trainer = build_trainer("cpast-fast", output / "f1", 0, quick, max_steps=steps)
    scene = json.loads((DEMO / "scene.json").read_text())
    gt = trimesh.load(DEMO / "gt_mesh.ply", process=False)
    resolution = resolution or trainer.config.mesh_resolution
    steps, training_seconds, evaluations = trainer.config.max_num_iterations, 0.0, []
    for step in range(steps):
        training_seconds += timed_iteration(trainer, step)
        if (step + 1) % every and step + 1 < steps:
            continue
        started = time.perf_counter()
        export_surface_mesh(trainer.pipeline, trainer.base_dir / "mesh.ply", resolution)
        mesh_seconds = time.perf_counter() - started
        f1 = evaluate(trainer.base_dir, gt, scene)["f1"]
        evaluations.append({"step": step + 1, "training_seconds": training_seconds, "mesh_seconds": mesh_seconds, "f1": f1})
    trainer.save_checkpoint(steps - 1)
    reached = next((e for e in evaluations if e["f1"][1] >= target), None)
    return {"target_f1_med": target, "mesh_resolution": resolution, "run_dir": str(trainer.base_dir), "evaluations": evaluations,
            "reached": reached, "seconds_to_target": None if reached is None else reached["training_seconds"] + reached["mesh_seconds"]}


def peak_resident_mb() -> float:
    """This process's peak resident memory. VmHWM, not ru_maxrss: a child forked from this big
    benchmark process would report the parent's peak in ru_maxrss even after exec."""
    status = Path("/proc/self/status")
    if status.is_file():
        for line in status.read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024  # kB -> MiB
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def mesh_worker(run_dir: Path, resolution: int) -> None:
    """In a fresh process: mesh the run at `resolution`, print time and peak memory as JSON."""
    from cpast_studio.exporter.export_mesh import export_surface_mesh
    from cpast_studio.utils.eval_utils import eval_setup

    _, pipeline, _ = eval_setup(run_dir / "config.yml")
    before = peak_resident_mb()
    path = run_dir / f"mesh_{resolution}.ply"
    started = time.perf_counter()
    export_surface_mesh(pipeline, path, resolution)
    seconds = time.perf_counter() - started
    peak = peak_resident_mb()
    mesh = trimesh.load(path, process=False)
    print(json.dumps({"resolution": resolution, "seconds": seconds, "peak_rss_mb": peak, "rss_before_mb": before,
                      "vertices": len(mesh.vertices), "faces": len(mesh.faces)}))


def measure_meshes(run_dir: Path, resolutions: list) -> list:
    rows = []
    for resolution in resolutions:
        result = subprocess.run([sys.executable, __file__, "--mesh-worker", str(run_dir), str(resolution)],
                                check=True, capture_output=True, text=True)
        rows.append(json.loads(result.stdout.strip().splitlines()[-1]))
    return rows


def tables(results: dict) -> str:
    m = results["machine"]
    lines = [f"Machine: {m['cpu']}, {m['cores']} cores, torch {m['torch']} ({m['torch_threads']} threads), python {m['python']}; "
             f"load average {m['load_average'][0]:.1f} at the start, {results['load_average_end'][0]:.1f} at the end.", ""]
    lines += ["## Training step", "", "| method | rays / batch | s / iteration | rays / s | s / 1k iterations | cost vs cpast |", "|---|---|---|---|---|---|"]
    for row in results["training"]:
        lines.append(f"| {row['method']} | {row['rays_per_batch']} | {row['seconds_per_iteration']:.3f} | {row['rays_per_second']:,.0f} | "
                     f"{row['seconds_per_1k_iterations']:,.0f} | {row['cost_vs_cpast']:.3f} |")
    f1 = results["time_to_f1"]
    reached = f1["reached"]
    lines += ["", f"## Time to F1 (cpast-fast defaults, theater, mesh at {f1['mesh_resolution']})", "",
              f"Target F1 at 1% of the width: {f1['target_f1_med']:.1f}; " + (
                  f"reached at step {reached['step']}: {reached['training_seconds']:.0f} s of training + {reached['mesh_seconds']:.0f} s "
                  f"for the mesh = **{f1['seconds_to_target']:.0f} s**." if reached else "not reached."), "",
              "| step | training s | mesh s | " + " | ".join(f"F1 {t:.1%}" for t in RELATIVE_THRESHOLDS) + " |", "|---|---|---|---|---|---|"]
    for e in f1["evaluations"]:
        lines.append(f"| {e['step']} | {e['training_seconds']:.0f} | {e['mesh_seconds']:.0f} | " + " | ".join(f"{v:.1f}" for v in e["f1"]) + " |")
    lines += ["", "## Mesh extraction (the model above, each resolution in a fresh process)", "",
              "| resolution | s | vs first | peak RSS MB | RSS before meshing MB | vertices | faces |", "|---|---|---|---|---|---|---|"]
    first = results["meshes"][0]["seconds"] if results["meshes"] else 1.0
    for row in results["meshes"]:
        lines.append(f"| {row['resolution']} | {row['seconds']:.1f} | {row['seconds'] / first:.1f}x | {row['peak_rss_mb']:,.0f} | "
                     f"{row['rss_before_mb']:,.0f} | {row['vertices']:,} | {row['faces']:,} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="tiny sizes: a smoke test of the script, not a measurement")
    parser.add_argument("--rays", type=int, help="rays per batch of every method in the step comparison (default 512; quick: 32)")
    parser.add_argument("--rounds", type=int, default=3, help="measured rounds of the step comparison (after one warm-up round)")
    parser.add_argument("--target-f1", type=float, default=55.9, help="F1 at 1%% of the width to reach (default: what cpast-fast's defaults reached on the demo before the faster hash grid, commit 414fa48^: 600 steps, 483 s of training + 55 s for the mesh on this project's CPU machine)")
    parser.add_argument("--f1-every", type=int, help="steps between mesh evaluations (default 100; quick: 5)")
    parser.add_argument("--mesh-resolutions", type=int, nargs="+", help="default 256 512 1024; quick: 32 64")
    parser.add_argument("--threads", type=int, help="torch threads (default: torch's choice)")
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/cpast_speed"))
    parser.add_argument("--meshes-only", action="store_true", help="measure only the mesh extraction again, of the run in the earlier results")
    parser.add_argument("--mesh-worker", nargs=2, metavar=("RUN_DIR", "RESOLUTION"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.mesh_worker:
        return mesh_worker(Path(args.mesh_worker[0]), int(args.mesh_worker[1]))
    quick = args.quick
    name = "speed_quick" if quick else "speed"
    resolutions = args.mesh_resolutions or ([32, 64] if quick else [256, 512, 1024])
    if args.meshes_only:  # the earlier results, with the mesh extraction measured again
        results = json.loads((RESULTS / f"{name}.json").read_text())
    else:
        results = {"machine": machine(), "quick": quick}
        results["training"] = measure_training(args.work_dir, args.rays or (32 if quick else 512), 1 if quick else args.rounds, quick)
        results["time_to_f1"] = time_to_f1(args.work_dir, args.target_f1, args.f1_every or (5 if quick else 100), 10 if quick else 0, 32 if quick else 0, quick)
    results["meshes"] = measure_meshes(Path(results["time_to_f1"]["run_dir"]), resolutions)
    results["load_average_end"] = list(os.getloadavg())
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(results, indent=1))
    (RESULTS / f"{name}.md").write_text("# Speed\n\n" + tables(results) + "\n")
    print(tables(results))


if __name__ == "__main__":
    main()
