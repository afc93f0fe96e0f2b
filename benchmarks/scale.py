"""Archives at their real size: time to the first step, peak memory and step speed of cpast-fast.

    python benchmarks/scale.py                              # 600 photos + 5M points, then 1,400 + 10M
    python benchmarks/scale.py --photos 600 --points 5000000  # one case
    python benchmarks/scale.py --quick                      # smoke version (60 photos, 200k points)

For each case it generates the archive (benchmarks/scale_archive.py; kept under --work-dir and
reused while its size is the same), then, each in a fresh process, as `ns-train cpast-fast`
does it (config, Trainer.setup, train_iteration):
- a first run with no cache: seconds from the process start (imports included) to the end of
  the first step, and the peak resident memory (VmHWM) up to then;
- a second run on the same workspace (the load's cache in place): the same two numbers;
- rays per second against the demo scene's (examples/theater): both trainers in one process,
  stepped in turns (--rounds of 5 steps each), so that other jobs on the machine slow both alike.

Writes benchmarks/results/scale.md and scale.json (scale_quick.* with --quick).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
RESULTS = REPO / "benchmarks" / "results"
CASES = ((600, 5_000_000), (1400, 10_000_000))
TARGETS = {600: (60.0, 4096.0), 1400: (120.0, 8192.0)}  # photos: (s to the first step, peak MB)
SECOND_RUN_TARGET_S = 20.0


def machine() -> dict:
    cpus = [line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines() if line.startswith("model name")]
    return {"cpu": cpus[0] if cpus else platform.machine(), "cores": os.cpu_count(), "load_average": list(os.getloadavg())}


def peak_resident_mb() -> float:
    """This process's peak resident memory (VmHWM)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024
    raise RuntimeError("no VmHWM in /proc/self/status")


def build_trainer(data: Path, output: Path):
    """cpast-fast's trainer on data, set up as ns-train sets it up."""
    from cpast_studio.plugins.registry import discover_methods
    from cpast_studio.scripts.train import prepare_config

    config = discover_methods()["cpast-fast"].config
    config.data, config.output_dir, config.vis = data, output, "none"
    trainer = prepare_config(config).setup()
    trainer.setup()
    return trainer


def worker(data: Path, output: Path, steps: int, spawned_at: float) -> None:
    """In a fresh process: cpast-fast's trainer on data; prints the timings as one JSON line."""
    imported_at = time.time()
    trainer = build_trainer(data, output)
    set_up_at = time.time()
    trainer.train_iteration(0)
    first_step_at = time.time()
    peak_at_first_step = peak_resident_mb()
    started = time.perf_counter()
    for step in range(1, steps + 1):
        trainer.train_iteration(step)
    seconds_per_step = (time.perf_counter() - started) / max(steps, 1)
    rays = trainer.config.pipeline.datamanager.train_num_rays_per_batch
    print(json.dumps({
        "import_s": imported_at - spawned_at, "setup_s": set_up_at - imported_at, "first_step_s": first_step_at - set_up_at,
        "to_first_step_s": first_step_at - spawned_at, "peak_mb_at_first_step": peak_at_first_step,
        "peak_mb": peak_resident_mb(), "seconds_per_step": seconds_per_step, "rays_per_second": rays / seconds_per_step,
    }))


def speed_worker(data: Path, output: Path, rounds: int) -> None:
    """In one process, the demo's trainer and data's, stepped in turns (5 steps each a round, after
    3 warm-up steps), so a busy machine slows both alike; prints the median s/step of each."""
    trainers = {"demo": build_trainer(DEMO, output), "archive": build_trainer(data, output)}
    seconds = {name: [] for name in trainers}
    steps_done = dict.fromkeys(trainers, 0)
    for round_index in range(rounds + 1):
        for name, trainer in trainers.items():
            for _ in range(3 if round_index == 0 else 5):
                started = time.perf_counter()
                trainer.train_iteration(steps_done[name])
                steps_done[name] += 1
                if round_index > 0:
                    seconds[name].append(time.perf_counter() - started)
    rays = trainers["demo"].config.pipeline.datamanager.train_num_rays_per_batch
    median = {name: sorted(values)[len(values) // 2] for name, values in seconds.items()}
    print(json.dumps({"steps_each": len(seconds["demo"]), "demo_rays_per_second": rays / median["demo"],
                      "archive_rays_per_second": rays / median["archive"], "ratio": median["demo"] / median["archive"]}))


def run_worker(data: Path, output: Path, steps: int, mode: str = "--worker") -> dict:
    spawned_at = time.time()
    result = subprocess.run([sys.executable, __file__, mode, str(data), str(output), str(steps), repr(spawned_at)],
                            capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"worker on {data} failed ({result.returncode}):\n{result.stderr[-3000:]}")
    return json.loads(result.stdout.strip().splitlines()[-1])


def clear_cache(data: Path) -> None:
    from cpast_studio.data.load_cache import cache_folder

    shutil.rmtree(cache_folder(data), ignore_errors=True)


def measure_case(work_dir: Path, photos: int, points: int, images_per_point: int, steps: int, rounds: int) -> dict:
    from scale_archive import generate

    data = work_dir / f"archive_{photos}_{points}"
    started = time.perf_counter()
    generate(data, photos, points, images_per_point)
    generate_s = time.perf_counter() - started
    clear_cache(data)
    first = run_worker(data, work_dir / "runs", steps)
    second = run_worker(data, work_dir / "runs", steps)
    speed = run_worker(data, work_dir / "runs", rounds, "--speed-worker")
    vis_bytes = (data / "dense" / "fused.ply.vis").stat().st_size
    return {"photos": photos, "points": points, "images_per_point": images_per_point, "generate_s": generate_s,
            "vis_mb": vis_bytes / 2**20, "first_run": first, "second_run": second, "speed": speed}


def verdict(value: float, limit: float) -> str:
    return "yes" if value < limit else "**no**"


def table(results: dict) -> str:
    machine, demo = results["machine"], results["demo"]
    lines = [f"Machine: {machine['cpu']}, {machine['cores']} cores; load average {machine['load_average'][0]:.1f} at the start, "
             f"{results['load_average_end'][0]:.1f} at the end. Rays/s: the archive's and the demo's trainers in one process, "
             f"{results['rounds']} rounds of 5 steps each in turns (median).", "",
             f"Demo ({DEMO.name}): {demo['to_first_step_s']:.1f} s to the end of the first step (load {demo['import_s'] + demo['setup_s']:.1f} s "
             f"+ step {demo['first_step_s']:.1f} s), {demo['peak_mb']:,.0f} MB peak, {demo['rays_per_second']:,.0f} rays/s.", "",
             "| photos | points | .vis MB | generate s | 1st run: s to end of step 1 (load + step) | peak MB | "
             "2nd run: s (load + step) | peak MB | rays/s, demo's (in turns) | ratio | targets met |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for case in results["cases"]:
        first, second = case["first_run"], case["second_run"]
        ratio = case["speed"]["ratio"]
        limit_s, limit_mb = TARGETS.get(case["photos"], (float("inf"), float("inf")))
        met = [f"time {verdict(first['to_first_step_s'], limit_s)}", f"memory {verdict(max(first['peak_mb'], second['peak_mb']), limit_mb)}",
               f"2nd run {verdict(second['to_first_step_s'], SECOND_RUN_TARGET_S)}", f"speed {'yes' if ratio >= 0.9 else '**no**'}"]
        lines.append(f"| {case['photos']:,} | {case['points']:,} | {case['vis_mb']:,.0f} | {case['generate_s']:.0f} | "
                     f"{run_cell(first)} | {first['peak_mb']:,.0f} | {run_cell(second)} | {second['peak_mb']:,.0f} | "
                     f"{case['speed']['archive_rays_per_second']:,.0f}, {case['speed']['demo_rays_per_second']:,.0f} | {ratio:.2f} | {', '.join(met)} |")
    return "\n".join(lines)


def run_cell(run: dict) -> str:
    return f"{run['to_first_step_s']:.1f} ({run['import_s'] + run['setup_s']:.1f} + {run['first_step_s']:.1f})"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--photos", type=int, help="one case: this many photos (with --points)")
    parser.add_argument("--points", type=int, help="one case: this many dense points (with --photos)")
    parser.add_argument("--images-per-point", type=int, default=12, help="images listed per point in fused.ply.vis")
    parser.add_argument("--steps", type=int, default=3, help="steps timed after the first in each run (scale.json only)")
    parser.add_argument("--quick", action="store_true", help="60 photos + 200k points, 3 steps: a smoke test, not a measurement")
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/cpast_scale"), help="where the archives and runs go")
    parser.add_argument("--rounds", type=int, default=4, help="rounds of 5 steps each, archive and demo in turns, for rays/s")
    parser.add_argument("--worker", nargs=4, help=argparse.SUPPRESS)
    parser.add_argument("--speed-worker", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        return worker(Path(args.worker[0]), Path(args.worker[1]), int(args.worker[2]), float(args.worker[3]))
    if args.speed_worker:
        return speed_worker(Path(args.speed_worker[0]), Path(args.speed_worker[1]), int(args.speed_worker[2]))
    if (args.photos is None) != (args.points is None):
        parser.error("--photos and --points go together")
    cases = [(60, 200_000)] if args.quick else [(args.photos, args.points)] if args.photos else CASES
    steps, rounds = (3, 1) if args.quick else (args.steps, args.rounds)
    results = {"machine": machine(), "steps": steps, "rounds": rounds, "command": " ".join(sys.argv)}
    results["demo"] = run_worker(DEMO, args.work_dir / "runs", steps)
    results["cases"] = [measure_case(args.work_dir, photos, points, args.images_per_point, steps, rounds) for photos, points in cases]
    results["load_average_end"] = list(os.getloadavg())
    name = "scale_quick" if args.quick else "scale"
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(results, indent=1))
    (RESULTS / f"{name}.md").write_text(f"# Archives at their real size\n\n`{results['command']}`\n\n" + table(results) + "\n")
    print(table(results))


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    main()
