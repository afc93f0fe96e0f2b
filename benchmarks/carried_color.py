"""Time and scores of the color carried to the vertices no color photo sees: its hue computed once
per cell of the search space (ns-extract-mesh's default) against computed at every unseen vertex,
on the same mesh of a trained run, at each resolution; ns-eval-mesh --data's color rows for both.

    python benchmarks/carried_color.py --run outputs/theater/cpast-fast/<timestamp> --scene examples/theater

writes benchmarks/results/carried_color_<scene>.md and .json.
"""

from __future__ import annotations

import cv2  # noqa: F401  (before pycolmap, which the pipeline imports: PNG writes hang otherwise)

import argparse
import json
import subprocess
import sys
import time
from datetime import date
from pathlib import Path
from unittest import mock

import numpy as np
import trimesh

from cpast_studio.exporter import export_mesh
from cpast_studio.exporter.carried_color import REPRESENTATIVE_CELL, carry_color_to_unseen
from cpast_studio.exporter.mesh_io import save_mesh
from cpast_studio.utils.eval_utils import eval_setup

sys.path.insert(0, str(Path(__file__).resolve().parent))
from speed import machine  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
ROWS = ("all", "colored", "seen_by_color", "gray_only")
VARIANTS = {"once a cell": REPRESENTATIVE_CELL, "every vertex": None}


def export_with_timed_carrier(pipeline, mesh_path: Path, resolution: int):
    """Exports as ns-extract-mesh does; returns the unseen vertices' count and, per variant, the carrier's
    seconds and colors [v, 3] on the inputs the export gave it."""
    calls = []

    def recording(colors, seen, positions, slopes=None):
        calls.append((colors, seen, positions, slopes))
        return carry_color_to_unseen(colors, seen, positions, slopes)

    with mock.patch.object(export_mesh, "carry_color_to_unseen", recording):
        export_mesh.export_surface_mesh(pipeline, mesh_path, resolution)
    if not calls:
        raise SystemExit(f"{mesh_path}: the run has no gray photos, so nothing is carried")
    colors, seen, positions, slopes = calls[0]
    timings = {}
    for name, cell in VARIANTS.items():
        start = time.perf_counter()
        carried = carry_color_to_unseen(colors, seen, positions, slopes, representative_cell=cell)
        timings[name] = (time.perf_counter() - start, carried)
    return int((~seen).sum()), timings


def scores(mesh_path: Path, scene: Path) -> dict:
    metrics_path = mesh_path.with_suffix(".json")
    subprocess.run([sys.executable, "-m", "cpast_studio.scripts.eval_mesh", "--pred", mesh_path, "--gt", scene / "gt_mesh.ply",
                    "--scene-json", scene / "scene.json", "--data", scene, "--output-path", metrics_path],
                   check=True, cwd=REPO, stdout=subprocess.DEVNULL)
    return json.loads(metrics_path.read_text())["color"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a finished run folder (config.yml)")
    parser.add_argument("--scene", type=Path, required=True, help="the generated scene it trained on (gt_mesh.ply, scene.json)")
    parser.add_argument("--resolutions", type=int, nargs="+", default=[256, 512])
    args = parser.parse_args()
    _, pipeline, _ = eval_setup(args.run / "config.yml")
    work = args.run / "carried_color"
    work.mkdir(exist_ok=True)
    name, cpu = args.scene.name, machine()
    lines = [f"# The carried color's hue once a cell against at every vertex: {name}", "",
             f"{date.today()}, {cpu['cpu']}, {cpu['cores']} cores; `python benchmarks/carried_color.py --run {args.run} "
             f"--scene {args.scene}`; ratios to a gray mesh's chromaticity error", "",
             "| resolution | unseen vertices | hue computed | seconds | speed-up | " + " | ".join(ROWS) + " |",
             "|---|---|---|---|---|" + "---|" * len(ROWS)]
    results = []
    for resolution in args.resolutions:
        shipped_path = work / f"mesh_{resolution}.ply"
        unseen, timings = export_with_timed_carrier(pipeline, shipped_path, resolution)
        mesh = trimesh.load(shipped_path, process=False)
        every_seconds = timings["every vertex"][0]
        for variant, (seconds, carried) in timings.items():
            path = work / f"mesh_{resolution}_{variant.replace(' ', '_')}.ply"
            mesh.visual.vertex_colors = np.round(carried * 255.0).astype(np.uint8)  # the vertices keep their order
            save_mesh(mesh, path)
            color = scores(path, args.scene)
            results.append({"resolution": resolution, "unseen_vertices": unseen, "variant": variant, "seconds": seconds,
                            "color": {row: color[row]["ratio"] for row in ROWS}})
            lines.append(f"| {resolution} | {unseen} | {variant} | {seconds:.1f} | {every_seconds / seconds:.1f}x | "
                         + " | ".join(f"{color[row]['ratio']:.4f}" for row in ROWS) + " |")
            print(lines[-1], flush=True)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"carried_color_{name}.md").write_text("\n".join(lines) + "\n")
    (RESULTS / f"carried_color_{name}.json").write_text(json.dumps({"run": str(args.run), "machine": cpu, "rows": results}, indent=1))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
