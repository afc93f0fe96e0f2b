"""`ns-eval-mesh --protocol neuralrecon-w` against an independent, literal version of
NeuralRecon-W's evaluation script (benchmarks/neuralrecon_w_reference.py), on trained meshes of
a Heritage-Recon-layout scene, with and without the SfM crop.

    python benchmarks/neuralrecon_w_agreement.py --scene /tmp/theater_hr --pred RUN/mesh.ply [RUN2/mesh.ply ...]

The scene is a folder made by `examples/make_synthetic_scene.py --layout heritage-recon` (or a
real Heritage-Recon scene with its <scene>.ply). Prints P / R / F1 per threshold and the AUC of
both, and their largest F1 difference; writes benchmarks/results/neuralrecon_w_agreement.md/json.
"""

from __future__ import annotations

import argparse
import json
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from benchmarks.neuralrecon_w_reference import read_config, reference_eval  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"


def ours(pred: Path, gt: Path, config: Path, thresholds: list, sfm_crop: Path | None) -> tuple[dict, float]:
    """ns-eval-mesh's JSON, and its wall time."""
    with tempfile.TemporaryDirectory() as folder:
        output = Path(folder) / "metrics.json"
        command = [str(Path(sys.executable).parent / "ns-eval-mesh"), "--protocol", "neuralrecon-w", "--pred", str(pred),
                   "--gt", str(gt), "--scene-config", str(config), "--thresholds", *map(str, thresholds), "--output-path", str(output)]
        if sfm_crop is not None:
            command += ["--sfm-crop", str(sfm_crop)]
        started = time.perf_counter()
        subprocess.run(command, check=True, capture_output=True)
        return json.loads(output.read_text()), time.perf_counter() - started


def compare(pred: Path, scene: Path, thresholds: list, crop: bool) -> dict:
    config = scene / "config.yaml"
    gt = scene / f"{read_config(config)['name']}.ply"
    model = scene / "dense" / "sparse" if crop else None
    mine, seconds = ours(pred, gt, config, thresholds, model)
    extra = {}
    if crop:  # ns-eval-mesh's defaults: config.yaml's track length, its voxel in gt units, 2 px
        extra = {"sfm_path": model, "track_length": mine["sfm_crop"]["min_track_length"],
                 "reproj_error": mine["sfm_crop"]["max_error"], "voxel_size": mine["sfm_crop"]["voxel_size"]}
    started = time.perf_counter()
    theirs = reference_eval(pred, gt, config, thresholds, **extra)
    return {"pred": str(pred), "sfm_crop": crop, "ours": mine, "reference": theirs,
            "largest_f1_difference": max(abs(a - b) for a, b in zip(mine["f1"], theirs["f1"])),
            "auc_f1_difference": abs(mine["auc"]["f1"] - theirs["auc"]["f1"]),
            "seconds": {"ours": seconds, "reference": time.perf_counter() - started}}


def table(rows: list) -> str:
    thresholds = rows[0]["ours"]["thresholds"]
    header = "| mesh | SfM crop | " + " | ".join(f"F1 {t} ours / reference" for t in thresholds)
    header += " | AUC F1 ours / reference | largest F1 difference | seconds ours / reference |"
    lines = [header, "|" + "---|" * (header.count("|") - 1)]
    for row in rows:
        pairs = " | ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(row["ours"]["f1"], row["reference"]["f1"]))
        auc = f"{row['ours']['auc']['f1']:.2f} / {row['reference']['auc']['f1']:.2f}"
        seconds = f"{row['seconds']['ours']:.0f} / {row['seconds']['reference']:.0f}"
        name = Path(row["pred"]).parent.name + "/" + Path(row["pred"]).name
        lines.append(f"| {name} | {'yes' if row['sfm_crop'] else 'no'} | {pairs} | {auc} | {row['largest_f1_difference']:.2f} | {seconds} |")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", type=Path, required=True, help="a Heritage-Recon-layout scene folder")
    parser.add_argument("--pred", type=Path, nargs="+", required=True, help="meshes in the SfM frame (ns-train's mesh.ply)")
    parser.add_argument("--thresholds", type=float, nargs="+", default=[0.1, 0.2, 0.3])
    args = parser.parse_args()
    rows = [compare(pred, args.scene, args.thresholds, crop) for pred in args.pred for crop in (False, True)]
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "neuralrecon_w_agreement.json").write_text(json.dumps(rows, indent=1))
    command = shlex.join(["python", "benchmarks/neuralrecon_w_agreement.py", *sys.argv[1:]])
    (RESULTS / "neuralrecon_w_agreement.md").write_text(
        f"# ns-eval-mesh --protocol neuralrecon-w against a literal version of their script\n\nRun: `{command}`\n\n{table(rows)}\n")
    print(table(rows))


if __name__ == "__main__":
    main()
