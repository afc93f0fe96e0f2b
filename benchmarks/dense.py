"""Accuracy, completeness and speed of the dense points `ns-process-data dense` makes on the CPU,
on generated scenes with their true poses and ground truth:

    python benchmarks/dense.py                                  # the demo scene, photos at 400 px
    python benchmarks/dense.py --scenes theater chapel          # the chapel is generated (seed 1)
    python benchmarks/dense.py --workspaces /tmp/sets/chapel_big  # any generated workspace (gt_mesh.ply, scene.json)

For each scene, `ns-process-data dense --data SCENE --output-dir WORK/SCENE --overwrite
--max-image-size N` runs as a user runs it (timed, in its own process; the demo's shipped
examples/theater/dense/ is never written). Its dense/fused.ply and, beside it, the scene's
shipped dense/fused.ply (the generator's imitation of COLMAP's fusion: true surface points with
0.2% noise) are scored against the scene's gt mesh:

- accuracy: % of the fused points within 0.5 / 1 / 2% of the building's width of the gt surface
  (all points, and the points in the scored region);
- coverage: % of the gt surface that two photos see, inside the scored region (the scene's
  evaluation box plus 5% of the width, the region ns-eval-mesh scores), with a fused point within
  0.5 / 1 / 2% of the width (benchmarks/dense_truth.py: gt depth maps rasterized per photo).

Writes benchmarks/results/dense.md (the table), dense.json, and dense_<scene>.png (the fused
points from three sides: ours, the shipped points, the gt).
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import cv2
import numpy as np
import trimesh

sys.path.insert(0, str(Path(__file__).resolve().parent))
from ablation import RESULTS, scene_folder  # noqa: E402
from dense_truth import accuracy, coverage, seen_by_two  # noqa: E402
from speed import machine  # noqa: E402

from cpast_dataparser.fused_points import read_fused_ply  # noqa: E402
from cpast_studio.evaluation.crop_region import CropBox, crop_mesh  # noqa: E402
from cpast_studio.evaluation.mesh_metrics import CROP_EDGE  # noqa: E402

RELATIVE_THRESHOLDS = np.array([0.005, 0.01, 0.02])
CROP_MARGIN = 0.05
"""ns-eval-mesh's default: the evaluation box plus 5% of the width on every side."""
NUM_SAMPLES = 100_000
"""gt surface samples in the scored region (ns-eval-mesh's default count)."""


def run_dense(scene_dir: Path, output: Path, max_image_size: int, extra: list) -> dict:
    command = ["ns-process-data", "dense", "--data", str(scene_dir), "--output-dir", str(output), "--overwrite",
               "--max-image-size", str(max_image_size), *extra]
    print("$", " ".join(command), flush=True)
    started, cpu_before = time.perf_counter(), _children_cpu_seconds()
    subprocess.run(command, check=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    return {"command": " ".join(command), "seconds": time.perf_counter() - started,
            "cpu_seconds": _children_cpu_seconds() - cpu_before, "load_average_after": os.getloadavg()[0]}


def _children_cpu_seconds() -> float:
    """User + system CPU seconds of the finished child processes (on a busy machine a better
    measure of the work than the wall clock)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def score(points: np.ndarray, gt: trimesh.Trimesh, samples: np.ndarray, region: CropBox, width: float) -> dict:
    thresholds = RELATIVE_THRESHOLDS * width
    inside = region.contains(points) if len(points) else np.zeros(0, dtype=bool)
    return {"num_points": int(len(points)), "num_points_in_region": int(inside.sum()),
            "accuracy": accuracy(points, gt, thresholds).tolist(),
            "accuracy_in_region": accuracy(points[inside], gt, thresholds).tolist(),
            "coverage": coverage(points, samples, thresholds).tolist()}


def evaluate_scene(name: str, scene_dir: Path, work_dir: Path, args) -> dict:
    scene = json.loads((scene_dir / "scene.json").read_text(encoding="utf-8"))
    width = float(scene["building_width"])
    output = work_dir / name
    timing = run_dense(scene_dir, output, args.max_image_size, args.stereo_args) if not args.rescore else {"command": None, "seconds": None, "cpu_seconds": None}
    gt = trimesh.load(scene_dir / "gt_mesh.ply", process=False)
    region = CropBox.from_json(scene["eval_box"], CROP_MARGIN * width, "scored region")
    scored = crop_mesh(gt, region, CROP_EDGE * width, "ground-truth")
    samples, faces = trimesh.sample.sample_surface(scored, NUM_SAMPLES, seed=0)
    seen = seen_by_two(samples, scored.face_normals[faces], output / "dense", gt, width)
    clouds = {"ours": output / "dense" / "fused.ply", "shipped": scene_dir / "dense" / "fused.ply"}
    rows = {}
    for label, path in clouds.items():
        if path.is_file():
            rows[label] = score(read_fused_ply(path).positions, gt, samples[seen], region, width)
    picture(clouds, scene, gt, region, width, RESULTS / f"dense_{name}.png")
    photos = sorted((output / "dense" / "images").rglob("*.*"))
    sizes = [cv2.imread(str(p), cv2.IMREAD_UNCHANGED).shape[:2] for p in photos]
    return {"scene": name, "data": str(scene_dir), "num_photos": len(photos), "max_image_size": args.max_image_size,
            "longest_side": [int(min(max(s) for s in sizes)), int(max(max(s) for s in sizes))],
            "seen_by_two_fraction": float(seen.mean()), **timing, "clouds": rows}


def picture(clouds: dict, scene: dict, gt: trimesh.Trimesh, region: CropBox, width: float, path: Path) -> None:
    """Rows: our points, the shipped points, the gt surface; three views each, the scored region."""
    from mesh_pictures import render_points, view_directions

    up = np.asarray(scene["world_transform"]["rotation"]) @ np.array([0.0, 0.0, 1.0])
    scored = crop_mesh(gt, region, CROP_EDGE * width, "ground-truth")
    center, radius = scored.bounds.mean(axis=0), np.linalg.norm(scored.extents) / 2
    rows, labels = [], []
    for label, cloud_path in clouds.items():
        if not cloud_path.is_file():
            continue
        cloud = trimesh.load(cloud_path, process=False)  # a trimesh.PointCloud; the normals are in the raw PLY data
        points = np.asarray(cloud.vertices)
        normals = np.stack([cloud.metadata["_ply_raw"]["vertex"]["data"][n] for n in ("nx", "ny", "nz")], axis=1)
        colors = np.asarray(cloud.colors[:, :3], dtype=np.float64) / 255
        inside = region.contains(points)
        rows.append([render_points(points[inside], normals[inside], colors[inside], center, radius, d, up, 320, splat=2)
                     for d in view_directions(scored, up)])
        labels.append(f"{label}: {int(inside.sum())} points")
    sampled, faces = trimesh.sample.sample_surface(scored, 200_000, seed=0)
    gray = np.full((len(sampled), 3), 0.8)
    rows.append([render_points(sampled, scored.face_normals[faces], gray, center, radius, d, up, 320) for d in view_directions(scored, up)])
    labels.append("ground truth")
    lines = []
    for views, label in zip(rows, labels):
        line = np.concatenate(views, axis=1)
        cv2.putText(line, label, (8, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (0, 0, 0), 2, cv2.LINE_AA)
        lines.append(line)
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), cv2.cvtColor(np.concatenate(lines, axis=0), cv2.COLOR_RGB2BGR))


def table(results: list) -> str:
    header = ("| scene | photos (px) | points | | accuracy 0.5% | 1% | 2% | in region: points | accuracy 1% | coverage 0.5% | 1% | 2% | minutes | CPU minutes |\n"
              "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    lines = [header]
    for result in results:
        for label, row in result["clouds"].items():
            timed = label == "ours" and result["seconds"] is not None
            minutes = f"{result['seconds'] / 60:.1f} | {result['cpu_seconds'] / 60:.1f}" if timed else "- | -"
            low, high = result["longest_side"]
            lines.append(f"| {result['scene']} | {result['num_photos']} ({low}-{high}) | {row['num_points']} | {label} | "
                         + " | ".join(f"{a:.1f}" for a in row["accuracy"])
                         + f" | {row['num_points_in_region']} | {row['accuracy_in_region'][1]:.1f} | "
                         + " | ".join(f"{c:.1f}" for c in row["coverage"]) + f" | {minutes} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="*", default=["theater"], choices=["theater", "chapel"])
    parser.add_argument("--workspaces", nargs="*", type=Path, default=[], help="generated workspaces (true poses, gt_mesh.ply, scene.json)")
    parser.add_argument("--max-image-size", type=int, default=400)
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/cpast_dense"))
    parser.add_argument("--rescore", action="store_true", help="run nothing: score the points of the last run under --work-dir again")
    parser.add_argument("--stereo-args", nargs=argparse.REMAINDER, default=[], help="more flags for ns-process-data dense (last)")
    args = parser.parse_args()
    scenes = [(name, scene_folder(name, args.work_dir / "scenes", "colmap")) for name in args.scenes]
    scenes += [(path.name, path) for path in args.workspaces]
    results = [evaluate_scene(name, folder, args.work_dir / "runs", args) for name, folder in scenes]
    report = {"date": time.strftime("%Y-%m-%d %H:%M"), "machine": machine(), "thresholds": RELATIVE_THRESHOLDS.tolist(), "results": results}
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "dense.json").write_text(json.dumps(report, indent=1))
    text = (f"# Dense points (benchmarks/dense.py), {report['date']}, {report['machine']['cpu']}, "
            f"load average {report['machine']['load_average'][0]:.1f} at the end\n\n{table(results)}\n")
    (RESULTS / "dense.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
