"""ns-eval-mesh --pred mesh.ply --gt gt.ply [--scene-json scene.json] [--eval-box box.json] [--output-path metrics.json]"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple

from cpast_studio.utils.cli import run_command
from cpast_studio.utils.colors import COLORED_THRESHOLD
from cpast_studio.utils.errors import CpastUserError


@dataclass
class EvalMesh:
    """Score a predicted mesh against a ground-truth mesh in the same frame (NeuralRecon-W style).

    Both meshes are cropped to the evaluation box (the scene's, as NeuralRecon-W's per-scene box;
    else the gt's oriented bounding box) enlarged by crop-margin x width, then sampled uniformly
    (area-weighted, fixed seed). Precision(t): % of
    predicted samples within t of the gt surface; recall(t): % of gt samples within t of the
    predicted surface (exact point-to-triangle distances); F1 = 2PR/(P+R). AUC: area under each
    curve over [0, auc-max] / auc-max, in %, by the midpoint rule: the mean of the curve at the
    auc-steps thresholds (i - 1/2) * auc-max / auc-steps (a perfect mesh: 100). Color (both meshes
    colored): mean L1 distance between the chromaticities rgb/(r+g+b) of each gt sample and of the
    prediction at its closest point (if within the largest threshold), over all and over colored gt
    samples, next to the same error for the prediction turned gray (ratio ~1: no better than gray)."""

    pred: Path
    """The predicted mesh (PLY/OBJ/...), e.g. from ns-extract-mesh."""
    gt: Path
    """The ground-truth mesh, in the same frame as the prediction."""
    thresholds: Optional[Tuple[float, ...]] = None
    """Distance thresholds in world units; overrides --relative-thresholds."""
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
    """Points sampled on each mesh."""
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
    output_path: Optional[Path] = None
    """Where to write the JSON; <pred stem>_metrics.json next to the prediction by default."""

    def main(self) -> None:
        from cpast_studio.evaluation.crop_region import read_eval_box
        from cpast_studio.evaluation.mesh_metrics import evaluate_meshes, load_mesh, read_scene_width

        self.check_flags()
        gt, pred = load_mesh(self.gt), load_mesh(self.pred)
        width, width_source = self.width, "--width"
        if width is None and self.scene_json is not None:
            width, width_source = read_scene_width(self.scene_json), str(self.scene_json)
        box_file = self.eval_box or self.scene_json
        eval_box = None if box_file is None else read_eval_box(box_file)
        if self.eval_box is not None and eval_box is None:
            raise CpastUserError(f"{self.eval_box}: no evaluation box (center, axes, half_extents) in it")
        metrics = evaluate_meshes(
            pred, gt, thresholds=self.thresholds, relative_thresholds=self.relative_thresholds, width=width,
            width_source=width_source, num_samples=self.num_samples,
            crop_margin=self.crop_margin if self.crop else None, eval_box=eval_box,
            eval_box_source=f"evaluation box of {box_file}", auc_max=self.auc_max, auc_steps=self.auc_steps,
            colored_threshold=self.colored_threshold, seed=self.seed,
        )
        metrics = {"pred": str(self.pred), "gt": str(self.gt), **metrics}
        print(format_report(metrics))
        output_path = self.output_path or self.pred.with_name(f"{self.pred.stem}_metrics.json")
        try:
            output_path.write_text(json.dumps(metrics, indent=1))
        except OSError as error:
            raise CpastUserError(f"{output_path}: cannot write ({error.strerror})") from error
        print(f"Metrics written to {output_path}")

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
        f"{'threshold':>12} {'x width':>8} {'precision':>10} {'recall':>8} {'F1':>8}",
    ]
    rows = zip(metrics["thresholds"], relative, metrics["precision"], metrics["recall"], metrics["f1"])
    for threshold, fraction, precision, recall, f1 in rows:
        lines.append(f"{threshold:>12.4g} {_number(fraction):>8} {precision:>10.2f} {recall:>8.2f} {f1:>8.2f}")
    auc = metrics["auc"]
    lines.append(f"{'AUC [0, ' + format(auc['t_max'], '.4g') + ']':>21} "
                 f"{auc['precision']:>10.2f} {auc['recall']:>8.2f} {auc['f1']:>8.2f}")
    lines.extend(_color_lines(metrics["color"]))
    return "\n".join(lines)


def _color_lines(color: dict) -> list:
    if not color["available"]:
        return [f"color: not scored ({color['reason']})"]
    lines = [f"color (mean L1 chromaticity error; {100 * color['matched_fraction']:.1f}% of gt samples "
             f"matched within {color['max_match_distance']:.4g}):",
             f"{'':>12} {'prediction':>10} {'gray ref.':>10} {'ratio':>7} {'samples':>8}"]
    for name in ("all", "colored"):
        row = color[name]
        lines.append(f"{name:>12} {_number(row['error']):>10} {_number(row['gray_reference']):>10} "
                     f"{_number(row['ratio'], 2):>7} {row['num_points']:>8}")
    return lines


def entrypoint() -> None:
    run_command(EvalMesh)


if __name__ == "__main__":
    entrypoint()
