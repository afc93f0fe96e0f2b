"""ns-process-data images --data photos/ --output-dir theater/
ns-process-data dense --data theater/ [--output-dir copy/]"""

from __future__ import annotations

import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, List, Literal, Optional

import tyro

from cpast_dataparser.process_data.mvs.dense_stereo import DenseStereoConfig
from cpast_studio.utils.cli import run_cli
from cpast_studio.utils.errors import CpastUserError

if TYPE_CHECKING:  # the modules themselves are imported on main(), so that --help stays fast
    from cpast_dataparser.process_data.photos import Photo


@dataclass
class ProcessImages:
    """Camera poses from a folder of photos (pycolmap on the CPU: SIFT features honoring masks,
    exhaustive matching, incremental mapping), written as the COLMAP workspace ns-train reads:
    images/, masks/, database.db, sparse/0, then dense points (dense/fused.ply and .vis, as
    `ns-process-data dense` makes them)."""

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
    skip_dense: bool = False
    """Stop after SfM: no dense points (training then uses the sparse geometry loss)."""
    dense: DenseStereoConfig = field(default_factory=DenseStereoConfig)
    """Dense stereo after SfM (as ns-process-data dense)."""

    def main(self) -> None:
        from cpast_dataparser.process_data import photos as photo_files
        from cpast_dataparser.process_data import workspace

        self._check_flags()
        self.dense.check(flag_prefix="dense.")
        photos_folder = photo_files.photo_folder(self.data)
        masks_folder = self.masks if self.masks is not None else photo_files.default_masks_folder(photos_folder)
        photos = photo_files.find_photos(photos_folder, masks_folder)
        workspace.check_output_folder(self.output_dir, photos_folder, photos, self.overwrite)
        hint = one_camera_hint(photos, self.camera_mode)
        if hint:
            print(hint)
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

        if not self.skip_dense:
            masks = self.output_dir / "masks"
            dense.write_dense_points(self.output_dir, self.output_dir / "sparse" / "0", self.output_dir / "images",
                                     masks if masks.is_dir() else None, self.dense, self.verbose)

    def _train_flags(self) -> str:
        from cpast_dataparser.process_data import dense

        return "" if (self.output_dir / "dense" / "fused.ply").is_file() else f" {dense.SPARSE_GEOMETRY_FLAG}"


def one_camera_hint(photos: List[Photo], camera_mode: str) -> Optional[str]:
    """A note suggesting --camera-mode single when every photo has one size (one camera's, likely) and
    each has its own camera: shared intrinsics pose such sets far more accurately (docs/sfm.md)."""
    from cpast_dataparser.process_data.mapping import MIN_PHOTOS_PER_PRINCIPAL_POINT

    sizes = {photo.size for photo in photos}
    if camera_mode != "per-image" or len(sizes) != 1 or len(photos) < MIN_PHOTOS_PER_PRINCIPAL_POINT:
        return None
    width, height = sizes.pop()
    return (f"note: all {len(photos)} photos are {width} x {height} px; if one camera took them, --camera-mode single "
            "poses them more accurately (one set of intrinsics, its principal point refined)")


@dataclass
class ProcessDense:
    """Dense points for a COLMAP workspace with a sparse model (sparse/0 or sparse/, images/,
    masks/ if any): multi-view stereo in torch (COLMAP's PatchMatch where pycolmap has CUDA), then
    COLMAP's fusion, written as dense/: fused.ply, fused.ply.vis, the undistorted model
    dense/sparse whose image order the .vis uses, and the depth and normal maps."""

    data: Path
    """The workspace."""
    output_dir: Optional[Path] = None
    """Where to write dense/; None: the workspace itself. Another folder first gets a copy of the workspace's images/, masks/ and model (as sparse/0): a workspace ns-train reads."""
    overwrite: bool = False
    """Replace the dense/ of an earlier run (kept otherwise), and in another --output-dir its photos and model."""
    verbose: bool = False
    """Show COLMAP's own log (lines per photo of undistortion and fusion)."""
    stereo: Annotated[DenseStereoConfig, tyro.conf.OmitArgPrefixes] = field(default_factory=DenseStereoConfig)

    def main(self) -> None:
        from cpast_dataparser.process_data import dense, dense_workspace

        self.stereo.check()
        output_dir = self.output_dir if self.output_dir is not None else self.data
        model_folder, images, masks = dense_workspace.prepare_output(self.data, output_dir, self.overwrite)
        dense.write_dense_points(output_dir, model_folder, images, masks, self.stereo, self.verbose)
        print(f"done: train with  ns-train cpast-fast --data {output_dir}")


def entrypoint() -> None:
    def parse_and_run() -> None:
        tyro.extras.subcommand_cli_from_dict({"images": ProcessImages, "dense": ProcessDense}, prog="ns-process-data").main()

    run_cli(parse_and_run)


if __name__ == "__main__":
    entrypoint()
