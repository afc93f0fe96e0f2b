"""Ablation of the paper's two losses (its Table: baseline, + color loss, + sparse geo,
+ dense geo, ours) and of cpast-fast's free-space loss (ours without it) on generated scenes,
at 10 views and at all views, 90% of them gray.

    python benchmarks/ablation.py                       # demo scene + chapel, both regimes
    python benchmarks/ablation.py --scenes theater --steps 300
    python benchmarks/ablation.py --settings "+ Dense geo" --keep-other-rows   # redo some rows
    python benchmarks/ablation.py --rescore     # score the last run's meshes again (new ground truth)
    python benchmarks/ablation.py --layout heritage-recon --scenes theater   # the paper's own route, below

Every setting trains `neus-w-fast` for the same number of steps with only the losses changed
(`cpast-fast` is the last row; the geometry losses use its lambda and draw), extracts its mesh, and
scores it against the scene's ground truth as `ns-eval-mesh --scene-json` does: both meshes
cropped to the scene's evaluation box (the building from the ground to its top, plus 5% of its
width), thresholds as fractions of the building's width. Writes, under
benchmarks/results/: ablation.md (the table), ablation.json, and ablation_<scene>_<regime>.png
(the meshes side by side).

`--layout heritage-recon` generates the scene as NeuralRecon-W ships Heritage-Recon (all photos
in color, a tsv split, semantic maps, a LiDAR-like gt in a georeferenced frame) and trains the
paper's regimes with the dataparser's own flags (train_subset 10 or all, gray_fraction 0.9);
each mesh is scored with NeuralRecon-W's protocol at the paper's 0.1 / 0.2 / 0.3 m against the
LiDAR points, and with the default one against the gt mesh. Results: ablation_heritage_recon.*.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import subprocess
import sys
import time
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap: see README, PNG writes hang otherwise)
import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
SETTINGS = {  # name -> (color loss, geometry loss, free-space loss): the paper's ablation table, and what the free-space loss adds
    "Baseline": ("rgb", "none", False),
    "+ Color loss": ("luminance", "none", False),
    "+ Sparse geo": ("rgb", "sparse", False),
    "+ Dense geo": ("rgb", "dense", False),
    "Ours without free space": ("luminance", "dense", False),
    "Ours (cpast-fast)": ("luminance", "dense", True),
}
RELATIVE_THRESHOLDS = (0.005, 0.01, 0.02)  # low / medium / high, fractions of the building width
METRE_THRESHOLDS = (0.1, 0.2, 0.3)  # the paper's low / medium / high on Brandenburg Gate, for --layout heritage-recon
HERITAGE_GRAY_FRACTION = 0.9  # the paper's: 90% of the (color) photos turned gray


def scene_folder(name: str, cache: Path, layout: str) -> Path:
    if name == "theater" and layout == "colmap":
        return REPO / "examples" / "theater"
    folder = cache / (name if layout == "colmap" else f"{name}_heritage_recon")
    if not (folder / "scene.json").is_file() or "eval_box" not in json.loads((folder / "scene.json").read_text()):
        extra = [] if layout == "colmap" else ["--layout", layout, "--gray-fraction", "0"]
        seed = "0" if name == "theater" else "1"
        subprocess.run([sys.executable, str(REPO / "examples" / "make_synthetic_scene.py"), "--output", str(folder),
                        "--scene", name, "--seed", seed, *extra], check=True)
    return folder


def load_scene(name: str, work_dir: Path, layout: str = "colmap") -> tuple:
    """The scene's folder, its scene.json, its ground-truth mesh and, for heritage-recon, its
    config.yaml and LiDAR points in the evaluation box."""
    scene_dir = scene_folder(name, work_dir / "scenes", layout)
    scene = json.loads((scene_dir / "scene.json").read_text())
    lidar = None
    if layout == "heritage-recon":
        from cpast_studio.evaluation.neuralrecon_w import load_gt_points
        from cpast_studio.evaluation.scene_config import read_scene_config

        config = read_scene_config(scene_dir / "config.yaml")
        lidar = (config, load_gt_points(scene_dir / f"{name}.ply", config.eval_bbx, 0, 0)[0])
    return scene_dir, scene, trimesh.load(scene_dir / "gt_mesh.ply", process=False), lidar


def ten_view_subset(scene: dict) -> list:
    """9 gray full views spread over the ring + the color photo that shows the colored part best."""
    gray_full = [image["name"] for image in scene["images"] if image["mode"] != "color" and image["kind"] == "full"]
    picks = [gray_full[i] for i in np.linspace(0, len(gray_full) - 1, 9).round().astype(int)]
    color = scene.get("color_images_showing_signature") or scene["color_images"]
    return picks + [color[0]]


def regime_options(layout: str, regime: str, scene: dict) -> dict:
    """The dataparser options of a regime: named photos for the COLMAP demo scenes; the paper's
    own draw (train_subset, gray_fraction) on a Heritage-Recon scene."""
    if layout == "colmap":
        return {"train_image_names": ten_view_subset(scene) if regime == "10" else []}
    return {"train_subset": 10 if regime == "10" else 0, "gray_fraction": HERITAGE_GRAY_FRACTION}


def train_setting(data: Path, output: Path, color_loss: str, geometry_loss: str, free_space: bool, steps: int, dataparser_options: dict) -> Path:
    from cpast_method.cpast_methods import with_color_appearance_loss
    from cpast_studio.plugins.registry import discover_methods
    from cpast_studio.scripts.train import train

    config = discover_methods()["neus-w-fast"].config  # a fresh copy for each row
    config.data, config.output_dir, config.timestamp = data, output, "run"
    config.max_num_iterations, config.steps_per_eval_batch, config.mesh_resolution = steps, 0, 256
    config.pipeline.model.color_loss, config.pipeline.model.geometry_loss = color_loss, geometry_loss
    cpast_fast_model = discover_methods()["cpast-fast"].config.pipeline.model
    config.pipeline.model.geometry_loss_mult = cpast_fast_model.geometry_loss_mult  # its lambda
    config.pipeline.model.geometry_loss_points_from = cpast_fast_model.geometry_loss_points_from  # and its draw
    if free_space:  # and its free-space loss
        config.pipeline.model.free_space_loss_mult = cpast_fast_model.free_space_loss_mult
    if color_loss == "luminance":  # the color appearance embedding loss, as cpast-fast has it
        with_color_appearance_loss(config)
    for option, value in dataparser_options.items():
        setattr(config.pipeline.datamanager.dataparser, option, value)
    train(config)
    return config.get_base_dir()


def evaluate(run_dir: Path, gt: trimesh.Trimesh, scene: dict, lidar=None) -> dict:
    """The default protocol's scores, and NeuralRecon-W's under "neuralrecon_w" given (config, LiDAR
    points); on a COLMAP-layout scene the color scores split by whether one of the run's color photos sees the gt."""
    from cpast_studio.evaluation.color_photos import read_run_color_photos
    from cpast_studio.evaluation.mesh_metrics import evaluate_meshes
    from cpast_studio.evaluation.neuralrecon_w import evaluate_neuralrecon_w
    from cpast_studio.scripts.eval_mesh import AUC_THRESHOLDS

    pred = trimesh.load(run_dir / "mesh.ply", process=False)
    seen_by_color = None
    if lidar is None:  # the gt mesh in the photos' frame
        photos = read_run_color_photos(run_dir / "config.yml")

        def seen_by_color(points, tolerance):
            return photos.seen_by(points, gt, tolerance) > 0
    metrics = evaluate_meshes(pred, gt, relative_thresholds=RELATIVE_THRESHOLDS, width=scene["building_width"],
                              width_source="scene.json", eval_box=scene["eval_box"], eval_box_source="scene.json's eval_box",
                              seen_by_color=seen_by_color)
    if lidar is not None:
        metrics["neuralrecon_w"] = evaluate_neuralrecon_w(pred, lidar[1], lidar[0], METRE_THRESHOLDS, AUC_THRESHOLDS)
    return metrics


def _number(value, digits: int) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def _scores(m: dict) -> str:
    """P | R | F1 at each threshold, then the AUC's."""
    auc = m["auc"]
    scores = " | ".join(f"{p:.1f} | {r:.1f} | {f:.1f}" for p, r, f in zip(m["precision"], m["recall"], m["f1"]))
    return f"{scores} | {auc['precision']:.1f} | {auc['recall']:.1f} | {auc['f1']:.1f}"


def _columns(prefix: str = "") -> str:
    scores = " | ".join(f"{prefix}{name} {t}" for t in ("low", "med", "high") for name in ("P", "R", "F1"))
    return scores + "".join(f" | {prefix}AUC {name}" for name in ("P", "R", "F1"))


def table(rows: list) -> str:
    """The results table; rows scored with NeuralRecon-W's protocol too get its columns (NRW) first."""
    heritage = any("neuralrecon_w" in row["metrics"] for row in rows)
    header = "| Scene | Views | Setting | " + (f"{_columns('NRW ')} | " if heritage else "")
    header += _columns() + " | color err (colored gt) | gray ref | ratio | seen_by_color ratio | gray_only ratio | minutes |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for row in rows:
        m = row["metrics"]
        color_rows = m.get("color") or {}
        colored = color_rows.get("colored") or {}
        color = " | ".join(_number(colored.get(key), digits) for key, digits in (("error", 3), ("gray_reference", 3), ("ratio", 2)))
        color += "".join(f" | {_number((color_rows.get(part) or {}).get('ratio'), 2)}" for part in ("seen_by_color", "gray_only"))
        theirs = f"{_scores(m['neuralrecon_w'])} | " if heritage else ""
        lines.append(f"| {row['scene']} | {row['views']} | {row['setting']} | {theirs}{_scores(m)} | {color} | {row['minutes']:.1f} |")
    return "\n".join(lines)


def mesh_picture(scene_dir: Path, scene: dict, runs: dict, gt: trimesh.Trimesh, path: Path) -> None:
    from cpast_studio.evaluation.crop_region import CropBox, crop_mesh
    from cpast_studio.evaluation.mesh_metrics import CROP_EDGE
    from mesh_pictures import save_mesh_pictures

    up = np.asarray(scene["world_transform"]["rotation"]) @ np.array([0.0, 0.0, 1.0])
    width = scene["building_width"]
    region = CropBox.from_json(scene["eval_box"], 0.05 * width, "scored region")  # ns-eval-mesh's default margin
    meshes = [crop_mesh(gt, region, CROP_EDGE * width, "ground-truth")]
    meshes += [trimesh.load(d / "mesh.ply", process=False) for d in runs.values()]
    save_mesh_pictures(meshes, ["ground truth"] + list(runs), up, path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenes", nargs="+", default=["theater", "chapel"])
    parser.add_argument("--regimes", nargs="+", default=["10", "all"], choices=["10", "all"])
    parser.add_argument("--steps", type=int, default=600, help="training steps of every setting (the same budget for all; cpast-fast alone defaults to 1200)")
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/cpast_ablation"))
    parser.add_argument("--keep-other-rows", action="store_true",
                        help="rerun only --settings and keep the other rows of results/ablation.json (same --steps and --work-dir)")
    parser.add_argument("--rescore", action="store_true",
                        help="train nothing: score every row of results/ablation.json again from its mesh under --work-dir")
    parser.add_argument("--layout", choices=["colmap", "heritage-recon"], default="colmap",
                        help="heritage-recon: the scenes as Heritage-Recon ships them, the paper's regimes, both protocols")
    args = parser.parse_args()
    base = RESULTS / ("ablation" if args.layout == "colmap" else "ablation_heritage_recon")
    if args.rescore:
        return rescore(args.work_dir, args.layout, base)

    kept = earlier_rows(args.steps, args.settings, base) if args.keep_other_rows else []
    rows = []
    for scene_name in args.scenes:
        scene_dir, scene, gt, lidar = load_scene(scene_name, args.work_dir, args.layout)
        for regime in args.regimes:
            options = regime_options(args.layout, regime, scene)
            runs = {}
            for setting in SETTINGS:
                folder = run_folder(args.work_dir, args.layout, scene_name, regime, setting)
                if setting not in args.settings:
                    if any(row["scene"] == scene_name and row["views"] == regime and row["setting"] == setting for row in kept):
                        runs[setting] = kept_run_dir(folder, scene_dir)
                    continue
                started = time.perf_counter()
                runs[setting] = train_setting(scene_dir, folder, *SETTINGS[setting], args.steps, options)
                metrics = evaluate(runs[setting], gt, scene, lidar)
                rows.append({"scene": scene_name, "views": regime, "setting": setting, "metrics": metrics, "minutes": (time.perf_counter() - started) / 60})
                write_results(in_table_order(kept + rows), args.steps, base)  # after every run: a long benchmark keeps what it has
            mesh_picture(scene_dir, scene, runs, gt, base.with_name(f"{base.name}_{scene_name}_{regime}.png"))
    print(table(in_table_order(kept + rows)))


def rescore(work_dir: Path, layout: str, base: Path) -> None:
    """The last results' rows scored again against the scenes' current ground truth (their
    training minutes kept), and their pictures drawn again."""
    earlier = json.loads(base.with_suffix(".json").read_text())
    rows, runs, scenes = [], {}, {}
    for row in earlier["rows"]:
        if row["scene"] not in scenes:
            scenes[row["scene"]] = load_scene(row["scene"], work_dir, layout)
        scene_dir, scene, gt, lidar = scenes[row["scene"]]
        run_dir = kept_run_dir(run_folder(work_dir, layout, row["scene"], row["views"], row["setting"]), scene_dir)
        rows.append({**row, "metrics": evaluate(run_dir, gt, scene, lidar)})
        runs.setdefault((row["scene"], row["views"]), (scene_dir, scene, gt, {}))[3][row["setting"]] = run_dir
    write_results(rows, earlier["steps"], base)
    for (scene_name, regime), (scene_dir, scene, gt, scene_runs) in runs.items():
        mesh_picture(scene_dir, scene, scene_runs, gt, base.with_name(f"{base.name}_{scene_name}_{regime}.png"))
    print(table(rows))


def run_folder(work_dir: Path, layout: str, scene_name: str, regime: str, setting: str) -> Path:
    scene_runs = work_dir / "runs" / (scene_name if layout == "colmap" else f"{scene_name}_heritage_recon")
    return scene_runs / regime / setting.replace(" ", "_").replace("+", "plus")


def kept_run_dir(output: Path, data: Path) -> Path:
    """Where train_setting put that run (its mesh is still there)."""
    from cpast_studio.engine.trainer_config import TrainerConfig

    return TrainerConfig(method_name="neus-w-fast", data=data, output_dir=output, timestamp="run").get_base_dir()


def earlier_rows(steps: int, rerun: list, base: Path) -> list:
    """The rows of the last results that this run does not redo (they must have the same budget)."""
    earlier = json.loads(base.with_suffix(".json").read_text())
    if earlier["steps"] != steps:
        raise SystemExit(f"{base.with_suffix('.json')}: its rows trained {earlier['steps']} steps, not --steps {steps}")
    return [row for row in earlier["rows"] if row["setting"] not in rerun]


def in_table_order(rows: list) -> list:
    scenes = list(dict.fromkeys(row["scene"] for row in rows))
    order = {setting: index for index, setting in enumerate(SETTINGS)}
    return sorted(rows, key=lambda row: (scenes.index(row["scene"]), ["10", "all"].index(row["views"]), order[row["setting"]]))


def write_results(rows: list, steps: int, base: Path) -> None:
    RESULTS.mkdir(parents=True, exist_ok=True)
    base.with_suffix(".json").write_text(json.dumps({"steps": steps, "rows": rows}, indent=1))
    command = shlex.join(["python", "benchmarks/ablation.py", *sys.argv[1:]])
    note = (f"Run: `{command}`, load average {os.getloadavg()[0]:.1f} at the end. Color columns: mean L1 chromaticity error on "
            "the colored part of the ground truth, the same for a gray copy of the prediction, and their ratio.\n\n"
            f"neus-w-fast, {steps} steps per setting, thresholds {RELATIVE_THRESHOLDS} of the building width.\n\n")
    if any("neuralrecon_w" in row["metrics"] for row in rows):
        note += (f"NRW columns: NeuralRecon-W's protocol against the LiDAR-like points, at {METRE_THRESHOLDS} m, AUC over "
                 "0.01..0.99 m; the regimes: train_subset 10 or all, gray_fraction "
                 f"{HERITAGE_GRAY_FRACTION} (selection_seed 0). The other columns: the default protocol against gt_mesh.ply.\n\n")
    base.with_suffix(".md").write_text("# Ablation\n\n" + note + table(rows) + "\n")


if __name__ == "__main__":
    main()
