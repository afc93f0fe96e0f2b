"""The photos-to-mesh route end to end (issue 18, item 4): photos only -> `ns-process-data images`
-> `ns-train cpast-fast`, against the same scene with its true poses and the generator's
(shipped-style) dense points.

    python benchmarks/photos_to_mesh.py                 # the textured theater set (benchmarks/sfm.py)
    python benchmarks/photos_to_mesh.py --sets chapel
    python benchmarks/photos_to_mesh.py --sets theater-one-camera   # one camera: --camera-mode single

Each route's mesh is scored as `ns-eval-mesh --scene-json` scores it against the true mesh; the
photos route's mesh is first brought from its SfM frame into the true one by the similarity that
aligns its posed cameras to the true ones (examples/synthetic/pose_errors.py). The true-pose
workspace is the same generator run without --photos-only (same seed: the same photos). Prints a
table and writes benchmarks/results/photos_to_mesh.md, .json (photos_to_mesh_<sets>.* for other
sets than the theater) and a picture per set.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap: PNG writes hang otherwise)
import numpy as np
import pycolmap
import trimesh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "examples"))
sys.path.insert(0, str(REPO / "benchmarks"))
from sfm import GENERATOR_FLAGS, PROCESS_FLAGS, SETS, photo_set, results_stem, run_info, write_results  # noqa: E402
from synthetic.pose_errors import pose_errors  # noqa: E402

from cpast_studio.evaluation.mesh_metrics import evaluate_meshes  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
RELATIVE_THRESHOLDS = (0.005, 0.01, 0.02)  # ns-eval-mesh's low / medium / high, fractions of the width
BIN = Path(sys.executable).parent
DEFAULT_SETS = ["theater"]  # the set; the results the docs quote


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


def score(mesh: trimesh.Trimesh, truth_folder: Path) -> dict:
    scene = json.loads((truth_folder / "scene.json").read_text(encoding="utf-8"))
    gt = trimesh.load(truth_folder / "gt_mesh.ply", process=False)
    return evaluate_meshes(mesh, gt, relative_thresholds=RELATIVE_THRESHOLDS, width=scene["building_width"],
                           width_source="scene.json", eval_box=scene["eval_box"], eval_box_source="scene.json's eval_box")


def photos_route(folder: Path, work: Path, name: str) -> dict:
    workspace = work / f"{name}_from_photos"
    process_seconds = timed([BIN / "ns-process-data", "images", "--data", folder / "photos", "--output-dir", workspace,
                             "--overwrite", *PROCESS_FLAGS.get(name, [])])
    run, train_seconds = train(workspace, work / "runs", f"{name}_from_photos")
    scene = json.loads((folder / "truth" / "scene.json").read_text(encoding="utf-8"))
    errors = pose_errors(pycolmap.Reconstruction(str(workspace / "sparse" / "0")),
                         pycolmap.Reconstruction(str(folder / "truth" / "sparse" / "0")), scene["building_width"])
    mesh = trimesh.load(run / "mesh.ply", process=False)
    mesh.vertices = errors.to_true_frame(mesh.vertices)
    mesh.export(run / "mesh_in_true_frame.ply")
    return {"route": "photos -> ns-process-data images -> ns-train cpast-fast", "mesh": str(run / "mesh_in_true_frame.ply"), **errors.summary(),
            "process_seconds": round(process_seconds), "train_seconds": round(train_seconds), "metrics": score(mesh, folder / "truth")}


def true_pose_route(cache: Path, work: Path, name: str) -> dict:
    workspace = true_pose_workspace(cache, name)
    run, train_seconds = train(workspace, work / "runs", f"{name}_true_poses")
    model = pycolmap.Reconstruction(str(workspace / "sparse" / "0"))
    return {"route": "true poses + generator's fused.ply -> ns-train cpast-fast", "mesh": str(run / "mesh.ply"), "photos": model.num_images(),
            "posed": model.num_reg_images(), "process_seconds": None, "train_seconds": round(train_seconds),
            "metrics": score(trimesh.load(run / "mesh.ply", process=False), workspace)}


def table(rows: list, info: dict) -> str:
    lines = [f"{info['date']}, {info['machine']['cpu']} ({info['machine']['cores']} cores, load average "
             f"{info['machine']['load_average'][0]:.1f} at the start). F1 in % at 0.5 / 1 / 2% of the building's width; "
             "the photos route's mesh aligned by its cameras' similarity to the true ones.", "",
             "| set | route | posed | accurate poses | F1 0.5% | F1 1% | F1 2% | ns-process-data s | ns-train s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        f1 = " | ".join(f"{value:.1f}" for value in row["metrics"]["f1"])  # in %, at RELATIVE_THRESHOLDS
        accurate = row.get("accurate", "-")
        process = "-" if row["process_seconds"] is None else row["process_seconds"]
        lines.append(f"| {row['set']} | {row['route']} | {row['posed']} / {row['photos']} | {accurate} | {f1} | {process} "
                     f"| {row['train_seconds']} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", choices=sorted(SETS), default=DEFAULT_SETS)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/cpast_sfm_sets"), help="where the sets are generated once")
    parser.add_argument("--work", type=Path, default=Path("/tmp/cpast_photos_to_mesh"), help="workspaces and runs")
    args = parser.parse_args()
    info = run_info("photos_to_mesh.py")
    rows = []
    for name in args.sets:
        folder = photo_set(args.cache, name)
        rows.append({"set": name, **photos_route(folder, args.work, name)})
        rows.append({"set": name, **true_pose_route(args.cache, args.work, name)})
        picture(folder / "truth", {row["route"].split(" -> ns-train")[0]: trimesh.load(row["mesh"], process=False) for row in rows[-2:]},
                RESULTS / f"photos_to_mesh_{name}.png")
        print(table(rows, info), flush=True)
    write_results(results_stem("photos_to_mesh", args.sets, DEFAULT_SETS), rows, info, table(rows, info))


if __name__ == "__main__":
    main()
