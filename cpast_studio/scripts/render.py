"""ns-render --load-config RUN/config.yml --output-dir renders/ [--cameras eval|train|orbit|path]

Renders a trained run with the average appearance embedding (as the paper evaluates) and writes,
per view, `<output-dir>/<view>_<output>.png`: rgb; normal (normalized-frame normals n mapped to
colors (n + 1) / 2); depth (normalized per image from near to far, turbo colormap: blue near,
red far; background and pixels of accumulation < 0.5 black); accumulation (foreground opacity,
gray). Views are named after the photo's file stem (eval/train), `orbit_000`..., or `path_000`...
The camera path file format is documented in `cpast_studio/utils/camera_paths.py`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import List, Literal, Optional, Tuple

from cpast_studio.utils.cli import run_command
from cpast_studio.utils.errors import CpastUserError

ViewSource = Literal["eval", "train", "orbit", "path"]
OutputName = Literal["rgb", "normal", "depth", "accumulation"]


@dataclass
class Render:
    """Render a trained run's photos, an orbit around the scene or a camera path into PNGs."""

    load_config: Path
    """A run's config.yml."""
    output_dir: Path = Path("renders")
    """Folder for the PNGs (created)."""
    cameras: Optional[ViewSource] = None
    """Views: the held-out photos (eval), the training photos (train), an orbit, or a camera path file (path); path if --camera-path-file is given, else eval."""
    camera_path_file: Optional[Path] = None
    """JSON camera path in the COLMAP world frame (format: cpast_studio/utils/camera_paths.py)."""
    num_orbit_views: int = 24
    """Views on the orbit (evenly spaced around the scene's up axis)."""
    orbit_elevation_deg: float = 20.0
    """Height of the orbit above the horizon, in degrees."""
    rendered_output_names: Tuple[OutputName, ...] = ("rgb", "normal", "depth")
    """Pictures written per view."""
    downscale: float = 1.0
    """Divide image size and intrinsics by this (fast previews on a CPU)."""
    max_views: Optional[int] = None
    """Render at most this many views (the first ones)."""
    device_type: Optional[Literal["cpu", "cuda", "auto"]] = None
    """Device; the run's by default."""

    def main(self) -> None:
        from cpast_studio.utils.camera_paths import read_camera_path
        from cpast_studio.utils.eval_utils import eval_setup

        source = self._view_source()
        camera_path = read_camera_path(self.camera_path_file) if source == "path" else None  # fail before loading
        _, pipeline, step = eval_setup(self.load_config, device_type=self.device_type)
        cameras, names = select_views(pipeline, source, camera_path, self.num_orbit_views, self.orbit_elevation_deg)
        cameras = downscaled(cameras, self.downscale)
        if self.max_views is not None:
            cameras, names = cameras[list(range(min(self.max_views, len(names))))], names[: self.max_views]
        render_views(pipeline.model, cameras, names, self.output_dir, self.rendered_output_names)
        print(f"{len(names)} {source} views of step {step} rendered into {self.output_dir}")

    def _view_source(self) -> ViewSource:
        """Check the flags; the view source they ask for."""
        source = self.cameras or ("path" if self.camera_path_file is not None else "eval")
        if source == "path" and self.camera_path_file is None:
            raise CpastUserError("--cameras path needs --camera-path-file FILE.json")
        if source != "path" and self.camera_path_file is not None:
            raise CpastUserError(f"{self.camera_path_file}: --camera-path-file is only used with --cameras path")
        if self.downscale <= 0:
            raise CpastUserError(f"--downscale must be positive, got {self.downscale}")
        if self.num_orbit_views < 1 or (self.max_views is not None and self.max_views < 1):
            raise CpastUserError("--num-orbit-views and --max-views must be at least 1")
        if not self.rendered_output_names:
            raise CpastUserError("--rendered-output-names needs at least one of rgb, normal, depth, accumulation")
        return source


def select_views(pipeline, source: ViewSource, camera_path, num_orbit_views: int, elevation_deg: float):
    """(Cameras in the normalized frame, view names) of the requested views."""
    from cpast_studio.utils.camera_paths import orbit_cameras, scene_up_axis, view_names

    datamanager = pipeline.datamanager
    train_outputs = datamanager.train_dataparser_outputs
    if source == "train":
        return datamanager.train_cameras, view_names(train_outputs.image_filenames)
    if source == "eval":
        if datamanager.num_eval_images == 0:
            raise CpastUserError(f"{train_outputs.image_filenames[0].parent}: the run has no eval views; use --cameras train")
        return datamanager.eval_cameras, view_names(datamanager.eval_dataparser_outputs.image_filenames)
    if source == "orbit":
        template = datamanager.train_cameras
        radius = pipeline.model.scene_box.sphere_radius
        cameras = orbit_cameras(template, scene_up_axis(template), num_orbit_views, radius, elevation_deg)
        return cameras, [f"orbit_{index:03d}" for index in range(num_orbit_views)]
    transform = train_outputs.dataparser_transform.double().cpu().numpy()
    cameras = camera_path.to_normalized_cameras(transform, float(train_outputs.dataparser_scale))
    return cameras, [f"path_{index:03d}" for index in range(len(cameras))]


def downscaled(cameras, downscale: float):
    """The cameras with image size and intrinsics divided by `downscale`."""
    import torch

    if downscale == 1.0:
        return cameras
    return cameras.rescaled(torch.full((len(cameras),), 1.0 / downscale))


def render_views(model, cameras, names: List[str], output_dir: Path, output_names) -> None:
    """Render each view and write its pictures `<output_dir>/<name>_<output>.png`."""
    from cpast_studio.utils.images import save_image_tensor
    from cpast_studio.utils.progress import progress_bar
    from cpast_studio.utils.render_pictures import PICTURES

    output_dir.mkdir(parents=True, exist_ok=True)
    for index in progress_bar(range(len(names)), "Rendering", unit="view"):
        outputs = {key: value.cpu() for key, value in model.get_outputs_for_camera(cameras, index).items()}
        for output_name in output_names:
            save_image_tensor(output_dir / f"{names[index]}_{output_name}.png", PICTURES[output_name](outputs))


def entrypoint() -> None:
    run_command(Render)


if __name__ == "__main__":
    entrypoint()
