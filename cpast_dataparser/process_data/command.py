"""ns-process-data images --data photos/ --output-dir theater/"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, List, Literal, Optional

from cpast_studio.utils.cli import run_cli
from cpast_studio.utils.errors import CpastUserError

if TYPE_CHECKING:  # the modules themselves are imported on main(), so that --help stays fast
    from cpast_dataparser.process_data.photos import Photo


@dataclass
class ProcessImages:
    """Camera poses from a folder of photos (pycolmap on the CPU: SIFT features honoring masks,
    exhaustive matching, incremental mapping), written as the COLMAP workspace ns-train reads:
    images/, masks/, database.db, sparse/0, and dense/fused.ply(.vis) when pycolmap has CUDA."""

    data: Path
    """Folder of photos (subfolders included; names are kept), or a workspace holding images/."""
    output_dir: Path
    """The workspace to write; the same folder as --data processes a workspace in place."""
    masks: Optional[Path] = None
    """Masks, <image name>.png or <stem>.png, 0 = ignore, the photo's size; None takes masks/ in the photo folder, or beside it when that is a workspace's images/ (COLMAP's layout)."""
    camera_model: Literal["SIMPLE_RADIAL", "RADIAL", "OPENCV", "PINHOLE", "SIMPLE_PINHOLE"] = "SIMPLE_RADIAL"
    """COLMAP camera model; SIMPLE_RADIAL (one focal length, one distortion term) is all that old lenses and scanned prints let matches pin down."""
    camera_mode: Literal["per-image", "per-folder", "single"] = "per-image"
    """One camera per photo, as archival photos come from different cameras, lenses and scans; per-folder or single when they do not."""
    max_image_size: int = 1600
    """Longest side SIFT sees (larger photos are shrunk for features only): more costs time and rarely poses more photos."""
    max_num_features: int = 8192
    """SIFT features kept per photo (COLMAP's default)."""
    overwrite: bool = False
    """Replace the database, model and dense points of an earlier run in output-dir (kept otherwise), and photos of the same name."""
    verbose: bool = False
    """Show COLMAP's own log (several lines per photo)."""

    def main(self) -> None:
        from cpast_dataparser.process_data import photos as photo_files
        from cpast_dataparser.process_data import workspace

        self._check_flags()
        photos_folder = photo_files.photo_folder(self.data)
        masks_folder = self.masks if self.masks is not None else photo_files.default_masks_folder(photos_folder)
        photos = photo_files.find_photos(photos_folder, masks_folder)
        workspace.check_output_folder(self.output_dir, photos_folder, photos, self.overwrite)
        self._pose_and_write(photos_folder, photos)
        self._add_dense_points()
        print(f"done: train with  ns-train cpast-fast --data {self.output_dir}{self._train_flags()}")

    def _check_flags(self) -> None:
        for name in ("max_image_size", "max_num_features"):
            if getattr(self, name) <= 0:
                raise CpastUserError(f"--{name.replace('_', '-')} must be positive, got {getattr(self, name)}.")

    def _pose_and_write(self, photos_folder: Path, photos: List[Photo]) -> None:
        """SfM in a temporary folder inside the workspace; once it succeeded the photos and masks
        are copied in, then its model and database replace the earlier run's."""
        from cpast_dataparser.process_data import sfm, workspace

        self.output_dir.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryDirectory(prefix=".ns-process-data-", dir=self.output_dir) as work_dir:
            reconstruction = sfm.reconstruct(photos_folder, photos, Path(work_dir), self.camera_model, self.camera_mode,
                                             self.max_image_size, self.max_num_features, self.verbose)
            print(f"writing the workspace {self.output_dir}")
            workspace.copy_photos_and_masks(self.output_dir, photos)
            workspace.install_run_outputs(Path(work_dir), self.output_dir, reconstruction)

    def _add_dense_points(self) -> None:
        from cpast_dataparser.process_data import dense

        if dense.can_run_dense_stereo():
            dense.dense_points(self.output_dir, self.max_image_size)
        else:
            print(dense.dense_points_note(self.output_dir))

    def _train_flags(self) -> str:
        from cpast_dataparser.process_data import dense

        return "" if (self.output_dir / "dense" / "fused.ply").is_file() else f" {dense.SPARSE_GEOMETRY_FLAG}"


def entrypoint() -> None:
    def parse_and_run() -> None:
        import tyro

        tyro.extras.subcommand_cli_from_dict({"images": ProcessImages}, prog="ns-process-data").main()

    run_cli(parse_and_run)


if __name__ == "__main__":
    entrypoint()
