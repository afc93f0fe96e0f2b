"""ns-eval-mesh --pred mesh.ply --gt gt.ply [--scene-json scene.json] [--eval-box box.json] [--data WORKSPACE] [--output-path metrics.json]
ns-eval-mesh --protocol neuralrecon-w --pred mesh.ply --gt lidar.ply --scene-config config.yaml --thresholds 0.1 0.2 0.3"""

from __future__ import annotations

import json
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional, Tuple

from cpast_studio.utils.cli import run_command
from cpast_studio.utils.colors import COLORED_THRESHOLD
from cpast_studio.utils.errors import CpastUserError

PAPER_THRESHOLDS = (0.1, 0.2, 0.3)
"""Low, Medium and High of the paper's Brandenburg Gate tables, metres."""
AUC_THRESHOLDS = (0.01, 1.0, 0.01)
"""START, STOP, STEP of np.arange: NeuralRecon-W's thresholds for Brandenburg Gate (eval_pipeline.sh), metres."""


@dataclass
class EvalMesh:
    """Score a predicted mesh against a ground truth.

    --protocol cpast (the default): against a ground-truth mesh in the same frame, as follows.
    --protocol neuralrecon-w: NeuralRecon-W's script, against a Heritage-Recon scene's LiDAR
    points (or a mesh) in their own frame: the prediction (SfM frame) mapped by config.yaml's
    sfm2gt, both cropped to its eval_bbx, the prediction sampled with as many points as the gt
    has there, nearest-neighbour distances both ways, thresholds in gt units, AUC the mean over
    --auc-thresholds (see cpast_studio/evaluation/neuralrecon_w.py and docs/heritage_recon.md).

    The cpast protocol:
    Both meshes are cropped to the evaluation box (the scene's, as NeuralRecon-W's per-scene box;
    else the gt's oriented bounding box) enlarged by crop-margin x width, then sampled uniformly
    (area-weighted, fixed seed). Precision(t): % of
    predicted samples within t of the gt surface; recall(t): % of gt samples within t of the
    predicted surface (exact point-to-triangle distances); F1 = 2PR/(P+R). AUC: area under each
    curve over [0, auc-max] / auc-max, in %, by the midpoint rule: the mean of the curve at the
    auc-steps thresholds (i - 1/2) * auc-max / auc-steps (a perfect mesh: 100). Color (both meshes
    colored): mean L1 distance between the chromaticities rgb/(r+g+b) of each gt sample and of the
    prediction at its closest point (if within the largest threshold), over all and over colored gt
    samples, next to the same error for the prediction turned gray (ratio ~1: no better than gray);
    with --data, also over the gt samples a training color photo sees (seen_by_color) and the rest
    (gray_only), where the color is the field's extrapolation."""

    pred: Path
    """The predicted mesh (PLY/OBJ/...), e.g. from ns-extract-mesh (neuralrecon-w: in the SfM frame, as ns-train writes it)."""
    gt: Path
    """The ground-truth mesh, in the same frame as the prediction (neuralrecon-w: the LiDAR point cloud or a mesh, gt frame)."""
    protocol: Literal["cpast", "neuralrecon-w"] = "cpast"
    """cpast: exact point-to-surface distances, relative thresholds; neuralrecon-w: NeuralRecon-W's script, for numbers next to theirs and the paper's."""
    thresholds: Optional[Tuple[float, ...]] = None
    """Distance thresholds in world units; overrides --relative-thresholds (neuralrecon-w: gt units, 0.1 0.2 0.3 if unset, the paper's)."""
    relative_thresholds: Tuple[float, ...] = (0.005, 0.01, 0.02)
    """Thresholds as fractions of the building width (low / medium / high)."""
    width: Optional[float] = None
    """Building width in world units; overrides --scene-json."""
    scene_json: Optional[Path] = None
    """A synthetic scene's scene.json whose building_width (else: largest gt OBB extent) and eval_box to use."""
    eval_box: Optional[Path] = None
    """JSON of the region to score, {"center": [3], "axes": [3, 3] (rows), "half_extents": [3]} in world
    units (or a scene.json with an "eval_box"); overrides --scene-json's; else the gt's oriented bounding box."""
    num_samples: int = 100_000
    """Points sampled on each mesh (neuralrecon-w: on a gt mesh; the prediction gets as many as the gt has points in the box)."""
    crop_margin: float = 0.05
    """Margin around the evaluation box, as a fraction of the width (some ground around the building)."""
    crop: bool = True
    """Score only the surface inside the evaluation box (--no-crop scores both meshes whole)."""
    auc_max: Optional[float] = None
    """Upper end of the AUC range in world units; the largest threshold by default."""
    auc_steps: int = 100
    """Thresholds (midpoints of equal intervals) averaged over the AUC range."""
    colored_threshold: float = COLORED_THRESHOLD
    """L1 chromaticity distance from gray above which a gt sample counts as colored (a red dome or a green copper spire, not stone)."""
    seed: int = 0
    """Seed of the surface sampling (the same for both meshes)."""
    refine_alignment: bool = False
    """Before scoring, move the prediction onto the gt by a similarity (scale, rotation, translation) ICP, as Tanks and Temples refines its alignment: for a mesh in a frame only roughly aligned to the gt, such as SfM's brought over by its cameras (within a few % of the width)."""
    data: Optional[Path] = None
    """The workspace the mesh was trained on: color scores also split by whether a color photo sees the gt sample (seen_by_color, gray_only)."""
    dataparser: str = "cpast-colmap"
    """The registered dataparser that reads --data (the one training used)."""
    scene_config: Optional[Path] = None
    """neuralrecon-w: the scene's config.yaml (eval_bbx, sfm2gt; min_track_length and voxel_size for --sfm-crop)."""
    auc_thresholds: Tuple[float, float, float] = AUC_THRESHOLDS
    """neuralrecon-w: START STOP STEP of the AUC's thresholds, np.arange's (NeuralRecon-W's range for Brandenburg Gate, metres)."""
    sfm_crop: Optional[Path] = None
    """neuralrecon-w: a COLMAP model (e.g. dense/sparse): score only voxels holding its well-tracked points, as their eval_pipeline.sh."""
    sfm_crop_track_length: Optional[int] = None
    """neuralrecon-w: SfM points seen by more than this many images make the crop; config.yaml's min_track_length if unset."""
    sfm_crop_max_error: float = 2.0
    """neuralrecon-w: and whose reprojection error is below this, pixels (their Brandenburg Gate value)."""
    sfm_crop_voxel_size: Optional[float] = None
    """neuralrecon-w: voxel size of the crop in gt units; config.yaml's voxel_size (SfM units) times sfm2gt's scale if unset."""
    output_path: Optional[Path] = None
    """Where to write the JSON; <pred stem>_metrics.json next to the prediction by default."""

    def main(self) -> None:
        self.check_flags()
        metrics = self.neuralrecon_w_metrics() if self.protocol == "neuralrecon-w" else self.cpast_metrics()
        metrics = {"pred": str(self.pred), "gt": str(self.gt), **metrics}
        print(format_neuralrecon_w_report(metrics) if self.protocol == "neuralrecon-w" else format_report(metrics))
        output_path = self.output_path or self.pred.with_name(f"{self.pred.stem}_metrics.json")
        try:
            output_path.write_text(json.dumps(metrics, indent=1))
        except OSError as error:
            raise CpastUserError(f"{output_path}: cannot write ({error.strerror})") from error
        print(f"Metrics written to {output_path}")

    def neuralrecon_w_metrics(self) -> dict:
        from cpast_studio.evaluation.mesh_metrics import load_mesh
        from cpast_studio.evaluation.neuralrecon_w import evaluate_neuralrecon_w, load_gt_points, sfm_crop_spec
        from cpast_studio.evaluation.scene_config import read_scene_config

        if self.scene_config is None:
            raise CpastUserError("--protocol neuralrecon-w needs --scene-config (the scene's config.yaml)")
        scene = read_scene_config(self.scene_config)
        box = scene.require("eval_bbx", "by --protocol neuralrecon-w")
        scene.require("sfm2gt", "by --protocol neuralrecon-w")
        pred = load_mesh(self.pred)
        gt_points, gt_description = load_gt_points(self.gt, box, self.num_samples, self.seed)
        crop = None if self.sfm_crop is None else sfm_crop_spec(
            self.sfm_crop, scene, self.sfm_crop_track_length, self.sfm_crop_max_error, self.sfm_crop_voxel_size)
        metrics = evaluate_neuralrecon_w(pred, gt_points, scene, self.thresholds or PAPER_THRESHOLDS,
                                         self.auc_thresholds, crop, self.seed)
        if metrics["points"]["pred_samples"] == 0:
            print(f"warning: no face of {self.pred} lies inside eval_bbx once mapped by sfm2gt "
                  "(is it in the SfM frame, as ns-train writes it?): every score is 0", file=sys.stderr)
        return {**metrics, "scene_config": str(self.scene_config), "gt_points": gt_description}

    def cpast_metrics(self) -> dict:
        from cpast_studio.evaluation.crop_region import read_eval_box
        from cpast_studio.evaluation.mesh_metrics import evaluate_meshes, load_mesh, read_scene_width

        gt, pred = load_mesh(self.gt), load_mesh(self.pred)
        width, width_source = self.width, "--width"
        if width is None and self.scene_json is not None:
            width, width_source = read_scene_width(self.scene_json), str(self.scene_json)
        box_file = self.eval_box or self.scene_json
        eval_box = None if box_file is None else read_eval_box(box_file)
        if self.eval_box is not None and eval_box is None:
            raise CpastUserError(f"{self.eval_box}: no evaluation box (center, axes, half_extents) in it")
        seen_by_color = None
        if self.data is not None:
            from cpast_studio.evaluation.color_photos import read_color_photos

            photos = read_color_photos(self.data, self.dataparser)
            print(f"{len(photos.color_indices)} of {len(photos.cameras)} training photos of {self.data} are in color")

            def seen_by_color(points, tolerance):  # the gt surface hides what lies behind it
                return photos.seen_by(points, gt, tolerance) > 0
        metrics = evaluate_meshes(
            pred, gt, thresholds=self.thresholds, relative_thresholds=self.relative_thresholds, width=width,
            width_source=width_source, num_samples=self.num_samples,
            crop_margin=self.crop_margin if self.crop else None, eval_box=eval_box,
            eval_box_source=f"evaluation box of {box_file}", auc_max=self.auc_max, auc_steps=self.auc_steps,
            colored_threshold=self.colored_threshold, seed=self.seed, seen_by_color=seen_by_color,
            refine_alignment=self.refine_alignment,
        )
        return {"protocol": "cpast", **metrics}

    def check_flags(self) -> None:
        chosen = self.thresholds if self.thresholds is not None else self.relative_thresholds
        if len(chosen) == 0 or min(chosen) <= 0:
            raise CpastUserError("thresholds must be positive (and at least one)")
        checks = {"--num-samples": self.num_samples, "--auc-steps": self.auc_steps,
                  "--width": self.width if self.width is not None else 1,
                  "--auc-max": self.auc_max if self.auc_max is not None else 1}
        for flag, value in checks.items():
            if value <= 0:
                raise CpastUserError(f"{flag} must be positive, got {value}")
        if self.refine_alignment and self.protocol == "neuralrecon-w":
            raise CpastUserError("--refine-alignment is for --protocol cpast (NeuralRecon-W's protocol maps by config.yaml's sfm2gt)")
        if self.crop_margin < 0:
            raise CpastUserError(f"--crop-margin must be >= 0, got {self.crop_margin}")


def _number(value: Optional[float], digits: int = 3) -> str:
    return "-" if value is None else f"{value:.{digits}f}"


def format_report(metrics: dict) -> str:
    """The metrics dict of evaluate_meshes as a readable table."""
    width, crop = metrics["width"], metrics["crop"]
    relative = metrics["relative_thresholds"] or [None] * len(metrics["thresholds"])
    kept = "not cropped" if crop is None else (f"cropped to the {crop['region']}: {100 * crop['pred_area_kept']:.1f}% "
                                               f"of the predicted and {100 * crop['gt_area_kept']:.1f}% of the gt area kept")
    lines = [
        f"pred {metrics['pred']}  vs  gt {metrics['gt']}",
        f"width {width['value']:.4g} ({width['source']}); {metrics['num_samples']} samples per mesh; {kept}",
    ]
    if metrics.get("alignment") is not None:
        lines.append(_alignment_line(metrics["alignment"]))
    lines.append(f"{'threshold':>12} {'x width':>8} {'precision':>10} {'recall':>8} {'F1':>8}")
    rows = zip(metrics["thresholds"], relative, metrics["precision"], metrics["recall"], metrics["f1"])
    for threshold, fraction, precision, recall, f1 in rows:
        lines.append(f"{threshold:>12.4g} {_number(fraction):>8} {precision:>10.2f} {recall:>8.2f} {f1:>8.2f}")
    auc = metrics["auc"]
    lines.append(f"{'AUC [0, ' + format(auc['t_max'], '.4g') + ']':>21} "
                 f"{auc['precision']:>10.2f} {auc['recall']:>8.2f} {auc['f1']:>8.2f}")
    lines.extend(_color_lines(metrics["color"]))
    return "\n".join(lines)


def _alignment_line(alignment: dict) -> str:
    return (f"alignment refined by ICP: scale {alignment['scale']:.4f}, rotation {alignment['rotation_deg']:.2f} deg; "
            f"it moved the prediction by {alignment['median_shift']:.2%} of the width (median), after it "
            f"{alignment['paired_share']:.1%} of its samples lie within {alignment['last_distance']:.0%} of the width of the gt")


def _color_lines(color: dict) -> list:
    if not color["available"]:
        return [f"color: not scored ({color['reason']})"]
    lines = [f"color (mean L1 chromaticity error; {100 * color['matched_fraction']:.1f}% of gt samples "
             f"matched within {color['max_match_distance']:.4g}):",
             f"{'':>13} {'prediction':>10} {'gray ref.':>10} {'ratio':>7} {'samples':>8}"]
    for name in ("all", "colored", "seen_by_color", "gray_only"):
        if name not in color:
            continue
        row = color[name]
        lines.append(f"{name:>13} {_number(row['error']):>10} {_number(row['gray_reference']):>10} "
                     f"{_number(row['ratio'], 2):>7} {row['num_points']:>8}")
    return lines


def format_neuralrecon_w_report(metrics: dict) -> str:
    """The metrics dict of evaluate_neuralrecon_w as a readable table."""
    points, crop = metrics["points"], metrics["sfm_crop"]
    lines = [f"pred {metrics['pred']}  vs  gt {metrics['gt']} (NeuralRecon-W's protocol, {metrics['scene_config']})",
             f"{points['gt_in_box']} gt points in eval_bbx, {points['pred_samples']} prediction samples"
             + ("" if crop is None else f"; SfM crop ({crop['anchors']} points, voxels of {crop['voxel_size']:.4g}) "
                                        f"keeps {points['gt_scored']} and {points['pred_scored']}"),
             f"{'threshold':>12} {'precision':>10} {'recall':>8} {'F1':>8}"]
    for threshold, precision, recall, f1 in zip(metrics["thresholds"], metrics["precision"], metrics["recall"], metrics["f1"]):
        lines.append(f"{threshold:>12.4g} {precision:>10.2f} {recall:>8.2f} {f1:>8.2f}")
    auc = metrics["auc"]
    lines.append(f"{'AUC ' + format(auc['start'], '.4g') + '..' + format(auc['t_max'], '.4g'):>12} "
                 f"{auc['precision']:>10.2f} {auc['recall']:>8.2f} {auc['f1']:>8.2f}")
    return "\n".join(lines)


def entrypoint() -> None:
    run_command(EvalMesh)


if __name__ == "__main__":
    entrypoint()
