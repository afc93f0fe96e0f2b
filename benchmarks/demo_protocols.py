"""Both ns-eval-mesh protocols on one mesh of the demo scene, at the same thresholds in metres.

    python benchmarks/demo_protocols.py --pred outputs/theater/cpast-fast/<timestamp>/mesh.ply

The demo (examples/theater) has no LiDAR and no config.yaml; this makes NeuralRecon-W-style
ones in a work folder: config.yaml with sfm2gt = the demo's COLMAP frame to its local metric
frame (scene.json's world_transform) and eval_bbx = the scene's evaluation box plus the default
protocol's 5% margin (axis-aligned in that frame), and the gt mesh in metres, which the
neuralrecon-w protocol samples with --num-samples points. Then both protocols score the mesh
at 0.5 / 1 / 2% of the building's width (0.165 / 0.33 / 0.66 m), the neuralrecon-w one at
several sample counts. Writes benchmarks/results/demo_protocols.md and .json.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
DEMO = REPO / "examples" / "theater"
RELATIVE_THRESHOLDS = (0.005, 0.01, 0.02)  # the default protocol's low / medium / high
MARGIN = 0.05  # the default protocol's crop margin, a share of the width


def metric_scene(work_dir: Path) -> tuple[Path, Path, float]:
    """config.yaml and the gt mesh in metres for the demo; its width in metres."""
    from cpast_studio.exporter.mesh_io import save_mesh, transform_mesh

    scene = json.loads((DEMO / "scene.json").read_text(encoding="utf-8"))
    world = scene["world_transform"]
    local_from_world = np.linalg.inv(np.asarray(world["world_from_local"]))
    box = scene["eval_box"]
    center = trimesh.transform_points(np.asarray([box["center"]]), local_from_world)[0]
    half = np.asarray(box["half_extents"]) / world["scale"] + MARGIN * scene["building_width_local_m"]
    work_dir.mkdir(parents=True, exist_ok=True)
    rows = ", ".join("[" + ", ".join(repr(float(v)) for v in row) + "]" for row in local_from_world)
    corners = ", ".join("[" + ", ".join(repr(float(v)) for v in c) + "]" for c in (center - half, center + half))
    config = work_dir / "config.yaml"
    config.write_text(f"{{name: theater, eval_bbx: [{corners}],\n sfm2gt: [{rows}]}}\n")
    gt = work_dir / "gt_mesh_metres.ply"
    save_mesh(transform_mesh(trimesh.load(DEMO / "gt_mesh.ply", process=False), local_from_world), gt)
    return config, gt, float(scene["building_width_local_m"])


def ns_eval_mesh(output: Path, *args) -> dict:
    command = [str(Path(sys.executable).parent / "ns-eval-mesh"), *map(str, args), "--output-path", str(output)]
    subprocess.run(command, check=True, capture_output=True)
    return json.loads(output.read_text())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--pred", type=Path, required=True, help="a mesh of the demo scene (COLMAP frame, ns-train's mesh.ply)")
    parser.add_argument("--samples", type=int, nargs="+", default=[100_000, 1_000_000], help="neuralrecon-w: gt samples")
    parser.add_argument("--work-dir", type=Path, default=Path("/tmp/cpast_demo_protocols"))
    args = parser.parse_args()
    config, gt, width_m = metric_scene(args.work_dir)
    metres = [t * width_m for t in RELATIVE_THRESHOLDS]
    results = {"pred": str(args.pred), "thresholds_m": metres,
               "cpast": ns_eval_mesh(args.work_dir / "cpast.json", "--pred", args.pred, "--gt", DEMO / "gt_mesh.ply",
                                     "--scene-json", DEMO / "scene.json"),
               "neuralrecon_w": {}}
    for count in args.samples:
        results["neuralrecon_w"][count] = ns_eval_mesh(
            args.work_dir / f"nrw_{count}.json", "--protocol", "neuralrecon-w", "--pred", args.pred, "--gt", gt,
            "--scene-config", config, "--thresholds", *metres, "--num-samples", count, "--auc-thresholds", 0.01, 0.67, 0.01)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "demo_protocols.json").write_text(json.dumps(results, indent=1))
    command = shlex.join(["python", "benchmarks/demo_protocols.py", *sys.argv[1:]])
    text = f"# Both protocols on one demo mesh\n\nRun: `{command}`\n\n{table(results)}\n"
    (RESULTS / "demo_protocols.md").write_text(text)
    print(table(results))


def table(results: dict) -> str:
    header = "| protocol | " + " | ".join(f"P / R / F1 at {t:.3f} m" for t in results["thresholds_m"]) + " | AUC F1 |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    rows = [("cpast (exact distances to the surface, 100k samples each)", results["cpast"])]
    rows += [(f"neuralrecon-w ({int(count):,} gt samples, as many on the prediction)", m) for count, m in results["neuralrecon_w"].items()]
    for name, m in rows:
        cells = " | ".join(f"{p:.1f} / {r:.1f} / {f:.1f}" for p, r, f in zip(m["precision"], m["recall"], m["f1"]))
        lines.append(f"| {name} | {cells} | {m['auc']['f1']:.1f} |")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
