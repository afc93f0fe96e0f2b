"""The photos-to-mesh route end to end (issue 18, item 4): photos only -> `ns-process-data images`
-> `ns-train cpast-fast`, against the same scene with its true poses and the generator's
(shipped-style) dense points.

    python benchmarks/photos_to_mesh.py                 # the textured theater set (benchmarks/sfm.py)
    python benchmarks/photos_to_mesh.py --sets chapel
    python benchmarks/photos_to_mesh.py --sets theater-one-camera   # one camera: --camera-mode single

Each route's mesh is scored as `ns-eval-mesh --scene-json` scores it against the true mesh; the
photos route's mesh is first brought from its SfM frame into the true one by the similarity that
aligns its posed cameras to the true ones (examples/synthetic/pose_errors.py), then scored again
after `ns-eval-mesh --refine-alignment`'s similarity ICP onto the true mesh (Tanks and Temples'
protocol; the true-pose route too, as a control). The route's dense points are scored the same
two ways: the share within 1% of the width of the true surface. The true-pose workspace is the
same generator run without --photos-only (same seed: the same photos). Prints a table and writes
benchmarks/results/photos_to_mesh.md, .json (photos_to_mesh_<sets>.* for other sets than the
theater) and a picture per set. `--rescore` scores the meshes and points of the last run again.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Optional

import cv2  # noqa: F401  (before pycolmap: PNG writes hang otherwise)
import numpy as np
import pycolmap
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "examples"))
sys.path.insert(0, str(REPO / "benchmarks"))
from dense_truth import accuracy  # noqa: E402
from sfm import GENERATOR_FLAGS, PROCESS_FLAGS, SETS, photo_set, results_stem, run_info, write_results  # noqa: E402
from synthetic.pose_errors import pose_errors  # noqa: E402

from cpast_dataparser.fused_points import read_fused_ply  # noqa: E402
from cpast_studio.evaluation.crop_region import CropBox  # noqa: E402
from cpast_studio.evaluation.icp_alignment import refine_alignment  # noqa: E402
from cpast_studio.evaluation.mesh_metrics import SurfaceIndex, evaluate_meshes  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
RELATIVE_THRESHOLDS = (0.005, 0.01, 0.02)  # ns-eval-mesh's low / medium / high, fractions of the width
BIN = Path(sys.executable).parent
DEFAULT_SETS = ["theater"]  # the set; the results the docs quote
POINT_THRESHOLD = 0.01  # of the width: the "within 1% of the true surface"
POINTS_FOR_ICP = 20_000  # dense points the similarity is fitted to, as ns-eval-mesh's ALIGNMENT_SAMPLES
PHOTOS_ROUTE = "photos -> ns-process-data images -> ns-train cpast-fast"
TRUE_POSE_ROUTE = "true poses + generator's fused.ply -> ns-train cpast-fast"


def true_pose_workspace(cache: Path, name: str) -> Path:
    """The set as a COLMAP workspace with its true model and the generator's fused.ply, generated when missing."""
    folder = cache / f"{name}_true_poses"
    if not (folder / "dense" / "fused.ply").is_file():
        command = [sys.executable, str(REPO / "examples" / "make_synthetic_scene.py"), "--output", str(folder), *SETS[name],
                   *[flag for flag in GENERATOR_FLAGS if flag != "--photos-only"]]
        print(f"generating {name} with true poses: {' '.join(command[1:])}", flush=True)
        subprocess.run(command, check=True)
    return folder


def timed(command: list) -> float:
    print("running:", " ".join(str(part) for part in command), flush=True)
    start = time.time()
    subprocess.run([str(part) for part in command], check=True)
    return time.time() - start


def train(workspace: Path, runs: Path, name: str) -> tuple:
    """(run folder, seconds) of ns-train cpast-fast with its defaults, mesh included."""
    seconds = timed([BIN / "ns-train", "cpast-fast", "--data", workspace, "--output-dir", runs, "--experiment-name", name,
                     "--timestamp", "run", "--vis", "none"])
    return runs / name / "cpast-fast" / "run", seconds


def picture(truth_folder: Path, meshes: dict, path: Path) -> None:
    """Views of the true mesh and of each route's {label: mesh} (true frame), cropped to the scored region."""
    from mesh_pictures import save_mesh_pictures

    from cpast_studio.evaluation.crop_region import CropBox, crop_mesh
    from cpast_studio.evaluation.mesh_metrics import CROP_EDGE

    scene = json.loads((truth_folder / "scene.json").read_text(encoding="utf-8"))
    width = scene["building_width"]
    region = CropBox.from_json(scene["eval_box"], 0.05 * width, "scored region")  # ns-eval-mesh's default margin
    gt = trimesh.load(truth_folder / "gt_mesh.ply", process=False)
    cropped = [crop_mesh(mesh, region, CROP_EDGE * width, label) for label, mesh in {"ground truth": gt, **meshes}.items()]
    up = np.asarray(scene["world_transform"]["rotation"]) @ np.array([0.0, 0.0, 1.0])
    save_mesh_pictures(cropped, ["ground truth", *meshes], up, path)


def score(mesh: trimesh.Trimesh, truth_folder: Path, refine: bool = False) -> dict:
    scene = json.loads((truth_folder / "scene.json").read_text(encoding="utf-8"))
    gt = trimesh.load(truth_folder / "gt_mesh.ply", process=False)
    return evaluate_meshes(mesh, gt, relative_thresholds=RELATIVE_THRESHOLDS, width=scene["building_width"],
                           width_source="scene.json", eval_box=scene["eval_box"], eval_box_source="scene.json's eval_box",
                           refine_alignment=refine)


def points_within(points: np.ndarray, truth_folder: Path) -> dict:
    """% of the dense points [n, 3] (true frame) in the scored region within POINT_THRESHOLD of the
    true surface: as they are, and after a similarity ICP of the points onto it."""
    scene = json.loads((truth_folder / "scene.json").read_text(encoding="utf-8"))
    width = scene["building_width"]
    gt = trimesh.load(truth_folder / "gt_mesh.ply", process=False)
    points = points[CropBox.from_json(scene["eval_box"], 0.05 * width, "scored region").contains(points)]
    subset = np.random.default_rng(0).permutation(len(points))[:POINTS_FOR_ICP]
    alignment, _ = refine_alignment(points[subset], SurfaceIndex(gt).closest_points, width)
    threshold = np.array([POINT_THRESHOLD * width])
    return {"cameras": float(accuracy(points, gt, threshold)[0]), "icp": float(accuracy(alignment.apply(points), gt, threshold)[0]),
            "icp_scale": alignment.scale}


def photos_route(folder: Path, work: Path, name: str, times: Optional[dict]) -> dict:
    """The route run (times None) or its last run scored again (times: its process and train seconds)."""
    workspace, run = work / f"{name}_from_photos", work / "runs" / f"{name}_from_photos" / "cpast-fast" / "run"
    if times is None:
        process_seconds = timed([BIN / "ns-process-data", "images", "--data", folder / "photos", "--output-dir", workspace,
                                 "--overwrite", *PROCESS_FLAGS.get(name, [])])
        run, train_seconds = train(workspace, work / "runs", f"{name}_from_photos")
        times = {"process_seconds": round(process_seconds), "train_seconds": round(train_seconds)}
    scene = json.loads((folder / "truth" / "scene.json").read_text(encoding="utf-8"))
    errors = pose_errors(pycolmap.Reconstruction(str(workspace / "sparse" / "0")),
                         pycolmap.Reconstruction(str(folder / "truth" / "sparse" / "0")), scene["building_width"])
    mesh = trimesh.load(run / "mesh.ply", process=False)
    mesh.vertices = errors.to_true_frame(mesh.vertices)
    mesh.export(run / "mesh_in_true_frame.ply")
    points = errors.to_true_frame(read_fused_ply(workspace / "dense" / "fused.ply").positions)
    return {"route": PHOTOS_ROUTE, "mesh": str(run / "mesh_in_true_frame.ply"), **errors.summary(), **times,
            "metrics": score(mesh, folder / "truth"), "metrics_icp": score(mesh, folder / "truth", refine=True),
            "points_within_1pct": points_within(points, folder / "truth")}


def true_pose_route(cache: Path, work: Path, name: str, times: Optional[dict]) -> dict:
    workspace = true_pose_workspace(cache, name)
    run = work / "runs" / f"{name}_true_poses" / "cpast-fast" / "run"
    if times is None:
        run, train_seconds = train(workspace, work / "runs", f"{name}_true_poses")
        times = {"process_seconds": None, "train_seconds": round(train_seconds)}
    model = pycolmap.Reconstruction(str(workspace / "sparse" / "0"))
    mesh = trimesh.load(run / "mesh.ply", process=False)
    return {"route": TRUE_POSE_ROUTE, "mesh": str(run / "mesh.ply"), "photos": model.num_images(),
            "posed": model.num_reg_images(), **times, "metrics": score(mesh, workspace),
            "metrics_icp": score(mesh, workspace, refine=True),
            "points_within_1pct": points_within(read_fused_ply(workspace / "dense" / "fused.ply").positions, workspace)}


def previous_times(stem: str) -> dict:
    """{(set, route): its process and train seconds} from the last results of these sets (for --rescore)."""
    path = RESULTS / f"{stem}.json"
    if not path.is_file():
        raise SystemExit(f"{path}: no earlier results to rescore")
    rows = json.loads(path.read_text(encoding="utf-8"))["rows"]
    return {(row["set"], row["route"]): {key: row[key] for key in ("process_seconds", "train_seconds")} for row in rows}


def table(rows: list, info: dict) -> str:
    lines = [f"{info['date']}, {info['machine']['cpu']} ({info['machine']['cores']} cores, load average "
             f"{info['machine']['load_average'][0]:.1f} at the start). F1 in % at 0.5 / 1 / 2% of the building's width, "
             "the photos route's mesh aligned by its cameras' similarity to the true ones; then at 1% after a similarity "
             "ICP onto the true mesh (`ns-eval-mesh --refine-alignment`). Dense points: % within 1% of the width of the "
             "true surface, aligned the same two ways.", "",
             "| set | route | posed | accurate poses | F1 0.5% | F1 1% | F1 2% | F1 1% after ICP | points within 1% (ICP) "
             "| ns-process-data s | ns-train s |",
             "|---|---|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        f1 = " | ".join(f"{value:.1f}" for value in row["metrics"]["f1"])  # in %, at RELATIVE_THRESHOLDS
        accurate = row.get("accurate", "-")
        process = "-" if row["process_seconds"] is None else row["process_seconds"]
        points = row["points_within_1pct"]
        lines.append(f"| {row['set']} | {row['route']} | {row['posed']} / {row['photos']} | {accurate} | {f1} "
                     f"| {row['metrics_icp']['f1'][1]:.1f} | {points['cameras']:.1f} ({points['icp']:.1f}) | {process} "
                     f"| {row['train_seconds']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", choices=sorted(SETS), default=DEFAULT_SETS)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/cpast_sfm_sets"), help="where the sets are generated once")
    parser.add_argument("--work", type=Path, default=Path("/tmp/cpast_photos_to_mesh"), help="workspaces and runs")
    parser.add_argument("--rescore", action="store_true", help="score the last run's meshes and points again, running nothing")
    args = parser.parse_args()
    info = run_info("photos_to_mesh.py")
    stem = results_stem("photos_to_mesh", args.sets, DEFAULT_SETS)
    times = previous_times(stem) if args.rescore else {}
    rows = []
    for name in args.sets:
        folder = photo_set(args.cache, name)
        rows.append({"set": name, **photos_route(folder, args.work, name, times.get((name, PHOTOS_ROUTE)))})
        rows.append({"set": name, **true_pose_route(args.cache, args.work, name, times.get((name, TRUE_POSE_ROUTE)))})
        picture(folder / "truth", {row["route"].split(" -> ns-train")[0]: trimesh.load(row["mesh"], process=False) for row in rows[-2:]},
                RESULTS / f"photos_to_mesh_{name}.png")
        print(table(rows, info), flush=True)
    write_results(stem, rows, info, table(rows, info))


if __name__ == "__main__":
    main()
