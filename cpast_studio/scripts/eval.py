"""ns-eval --load-config RUN/config.yml [--output-path eval.json]

PSNR and SSIM of a trained run on its held-out (eval) photos, rendered with the average
appearance embedding (as the paper evaluates). Masked pixels (the photo's mask, and the border
that undistortion leaves empty) do not count. Gray photos carry only luminance, so for a gray
view the rendering's luminance is compared with the photo's (Rec. 709, as the color loss); color
views compare RGB. Writes

    {"step": ..., "num_views": ..., "psnr": mean, "ssim": mean,
     "views": [{"name": "img_000.png", "gray": true, "psnr": ..., "ssim": ...}, ...]}

prints a table, and saves photo | rendering side by side per view in `<output stem>_images/`
(pixels that do not count dimmed).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TYPE_CHECKING, List, Literal, Optional

from cpast_studio.utils.cli import run_command
from cpast_studio.utils.errors import CpastUserError

if TYPE_CHECKING:  # torch is imported lazily, so --help stays fast
    from torch import Tensor

EXCLUDED_PIXEL_BRIGHTNESS = 0.3  # how dimmed pixels that do not count are in the side-by-side pictures


@dataclass
class Eval:
    """Score a trained run's renderings of its held-out photos (PSNR, SSIM; masks excluded)."""

    load_config: Path
    """A run's config.yml."""
    output_path: Path = Path("eval.json")
    """Where to write the scores (JSON); the pictures go to <its stem>_images/ beside it."""
    save_images: bool = True
    """Save photo | rendering side by side per view."""
    device_type: Optional[Literal["cpu", "cuda", "auto"]] = None
    """Device; the run's by default."""

    def main(self) -> None:
        from cpast_studio.utils.camera_paths import view_names
        from cpast_studio.utils.eval_utils import eval_setup
        from cpast_studio.utils.images import save_image_tensor
        from cpast_studio.utils.progress import progress_bar

        _, pipeline, step = eval_setup(self.load_config, device_type=self.device_type)
        photo_files = eval_photo_files(pipeline.datamanager)
        picture_names = view_names(photo_files)
        images_dir = self.output_path.with_name(f"{self.output_path.stem}_images")
        scores = []
        for index in progress_bar(range(len(photo_files)), "Evaluating", unit="view"):
            score, picture = evaluate_view(pipeline, index, photo_files[index].name)
            scores.append(score)
            if self.save_images:
                save_image_tensor(images_dir / f"{picture_names[index]}.png", picture)
        summary = summarize(step, scores)
        self.output_path.parent.mkdir(parents=True, exist_ok=True)
        self.output_path.write_text(json.dumps(summary, indent=2))
        print_table(summary)
        print(f"Scores of step {step} written to {self.output_path}" + (f", pictures to {images_dir}" if self.save_images else ""))


@dataclass
class ViewScore:
    name: str  # the photo's file name
    gray: bool
    psnr: float
    ssim: float


def eval_photo_files(datamanager) -> List[Path]:
    """The eval photos; warns when the run held none out (the dataparser then
    evaluates on the first training photo)."""
    if datamanager.num_eval_images == 0:
        raise CpastUserError(f"{datamanager.train_dataparser_outputs.image_filenames[0].parent}: the run has no eval views")
    eval_files = list(datamanager.eval_dataparser_outputs.image_filenames)
    if set(eval_files) & set(datamanager.train_dataparser_outputs.image_filenames):
        print("warning: the run held out no photos (eval-every-n 0): these are training-view scores")
    return eval_files


def evaluate_view(pipeline, index: int, name: str):
    """(ViewScore, photo | rendering [h, 2w, 3]) of eval view `index`."""
    from cpast_studio.data.batch import BatchKey
    from cpast_studio.utils.colors import luminance
    from cpast_studio.utils.image_metrics import psnr, ssim

    datamanager = pipeline.datamanager
    outputs = pipeline.model.get_outputs_for_camera(datamanager.eval_cameras, index)
    rendered = outputs["rgb"].detach().cpu().clamp(0, 1)  # [h, w, 3]
    batch = datamanager.eval_image_batch(index)
    photo, valid, gray = batch[BatchKey.IMAGE], batch["valid"], bool(batch[BatchKey.IS_GRAY])  # [h, w, 3], [h, w], []
    if not valid.any():
        raise CpastUserError(f"{datamanager.eval_dataparser_outputs.image_filenames[index]}: every pixel is masked out")
    compared_render, compared_photo = (luminance(rendered)[..., None], luminance(photo)[..., None]) if gray else (rendered, photo)
    score = ViewScore(
        name=name, gray=gray, psnr=float(psnr(compared_render, compared_photo, valid)),
        ssim=float(ssim(compared_render, compared_photo, valid)),
    )
    return score, side_by_side(photo, rendered, valid)


def side_by_side(photo: Tensor, rendered: Tensor, valid: Tensor) -> Tensor:
    """photo | rendering [h, 2w, 3], pixels that do not count dimmed in both."""
    import torch

    shade = torch.where(valid, 1.0, EXCLUDED_PIXEL_BRIGHTNESS)[..., None]  # [h, w, 1]
    return torch.cat([photo * shade, rendered * shade], dim=1)


def summarize(step: int, scores: List[ViewScore]) -> dict:
    """The JSON payload: means over the views and the per-view scores."""
    return {
        "step": step,
        "num_views": len(scores),
        "psnr": sum(score.psnr for score in scores) / len(scores),
        "ssim": sum(score.ssim for score in scores) / len(scores),
        "views": [asdict(score) for score in scores],
    }


def print_table(summary: dict) -> None:
    views = summary["views"]
    width = max([len(view["name"]) for view in views] + [len(f"mean ({len(views)} views)")])
    print(f"{'view':<{width}}  gray   PSNR    SSIM")
    for view in views:
        print(f"{view['name']:<{width}}  {'yes' if view['gray'] else 'no':<4} {view['psnr']:6.2f}  {view['ssim']:6.4f}")
    mean_label = f"mean ({summary['num_views']} views)"
    print(f"{mean_label:<{width}}       {summary['psnr']:6.2f}  {summary['ssim']:6.4f}")


def entrypoint() -> None:
    run_command(Eval)


if __name__ == "__main__":
    entrypoint()
