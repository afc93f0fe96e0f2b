"""Measured color against extrapolated color on a trained run of a generated scene: the mesh with
--color-confidence, colored where no color photo looks as ns-extract-mesh does by default (the hue
measured on the surfaces most like it) and by the color field's extrapolation (--unseen-color
field); ns-eval-mesh --data's seen_by_color / gray_only rows for both, and a picture of the two
meshes beside the confidence mesh (cropped to the scored region).

    python benchmarks/color_confidence.py --run outputs/theater/cpast-fast/<timestamp> --scene examples/theater

writes benchmarks/results/color_confidence_<scene>.md, .json and .png.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import trimesh

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
ROWS = ("all", "colored", "seen_by_color", "gray_only")
UNSEEN_COLORS = ("measured", "field")  # ns-extract-mesh --unseen-color: its default, and the field's extrapolation


def run(*command) -> None:
    subprocess.run([sys.executable, "-m", *map(str, command)], check=True, cwd=REPO)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, required=True, help="a finished run folder (config.yml)")
    parser.add_argument("--scene", type=Path, required=True, help="the generated scene it trained on (gt_mesh.ply, scene.json)")
    parser.add_argument("--resolution", type=int, default=256)
    args = parser.parse_args()
    work = args.run / "color_confidence"
    name = args.scene.name
    lines = [f"# Color where a color photo looks, and where not: {name}", "",
             f"`python benchmarks/color_confidence.py --run {args.run} --scene {args.scene}` (mesh at {args.resolution})", "",
             "| unseen color | gt samples | chromaticity error | gray mesh's | ratio | samples |", "|---|---|---|---|---|---|"]
    results = {}
    for unseen_color in UNSEEN_COLORS:
        mesh_path, metrics_path = work / f"mesh_{unseen_color}.ply", work / f"metrics_{unseen_color}.json"
        run("cpast_studio.scripts.extract_mesh", "--load-config", args.run / "config.yml", "--output-path", mesh_path,
            "--resolution", args.resolution, "--color-confidence", "--unseen-color", unseen_color)
        run("cpast_studio.scripts.eval_mesh", "--pred", mesh_path, "--gt", args.scene / "gt_mesh.ply",
            "--scene-json", args.scene / "scene.json", "--data", args.scene, "--output-path", metrics_path)
        results[unseen_color] = color = json.loads(metrics_path.read_text())["color"]
        for row in ROWS:
            values = color[row]
            lines.append(f"| {unseen_color} | {row} | {values['error']:.3f} | {values['gray_reference']:.3f} | {values['ratio']:.2f} | {values['num_points']} |")
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"color_confidence_{name}.md").write_text("\n".join(lines) + "\n")
    (RESULTS / f"color_confidence_{name}.json").write_text(json.dumps({"run": str(args.run), "color": results}, indent=1))
    save_picture(args.scene, [work / f"mesh_{unseen_color}.ply" for unseen_color in UNSEEN_COLORS], RESULTS / f"color_confidence_{name}.png")
    print("\n".join(lines))


def save_picture(scene_dir: Path, mesh_paths: list, path: Path) -> None:
    sys.path.insert(0, str(REPO / "benchmarks"))
    from cpast_studio.evaluation.crop_region import CropBox, crop_mesh
    from cpast_studio.evaluation.mesh_metrics import CROP_EDGE
    from cpast_studio.exporter.export_mesh import confidence_mesh_path
    from mesh_pictures import save_mesh_pictures

    scene = json.loads((scene_dir / "scene.json").read_text())
    up = np.asarray(scene["world_transform"]["rotation"]) @ np.array([0.0, 0.0, 1.0])
    width = scene["building_width"]
    region = CropBox.from_json(scene["eval_box"], 0.05 * width, "scored region")
    meshes = [crop_mesh(trimesh.load(p, process=False), region, CROP_EDGE * width, "predicted")
              for p in (*mesh_paths, confidence_mesh_path(mesh_paths[0]))]
    labels = [f"unseen color: {unseen_color}" for unseen_color in UNSEEN_COLORS]
    save_mesh_pictures(meshes, labels + ["seen by a color photo (orange) or only gray ones (blue)"], up, path)


if __name__ == "__main__":
    main()
