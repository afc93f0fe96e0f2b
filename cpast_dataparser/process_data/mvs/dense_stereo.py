"""Dense points without CUDA: multi-view stereo in torch (on the CPU, or a GPU when there is one)
and COLMAP's fusion, in COLMAP's dense workspace layout:

    dense/images/, dense/sparse/     undistorted photos and their PINHOLE model (pycolmap)
    dense/masks/<name>.png           undistorted masks (0 = no depth there)
    dense/stereo/patch-match.cfg     each photo's source photos
    dense/stereo/depth_maps/<name>.photometric.bin, .geometric.bin   (and normal_maps/ alike)
    dense/stereo/previews/<name>.png photo | depth | normal of the filtered maps
    dense/fused.ply, fused.ply.vis   COLMAP's stereo fusion of the .geometric maps

Three passes over the photos, one photo and its sources in memory at a time: photometric
PatchMatch, then geometric PatchMatch (the sources' photometric maps in the cost, COLMAP's
geom_consistency), COLMAP's filter and a filter of depths their neighbours' planes do not
support, then fusion.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Literal, Optional

from cpast_studio.configs.base_config import InstantiateConfig, Target


@dataclass
class DenseStereoConfig(InstantiateConfig):
    """Multi-view stereo and fusion; the defaults are COLMAP's unless said otherwise."""

    _target: Target = "cpast_dataparser.process_data.mvs.dense_stereo:DenseStereo"
    max_image_size: int = 400
    """Longest side of the undistorted photos stereo runs on (COLMAP: 2000 on a GPU); the time grows with its square."""
    max_source_images: int = 5
    """Source photos per photo, most shared sparse points first (COLMAP: 20 on a GPU); the time grows with it."""
    min_triangulation_angle: float = 1.0
    """Degrees; sources seeing the shared points from closer viewpoints are left out."""
    window_radius: int = 3
    """Matching window half-size in pixels (COLMAP: 5 at up to 2000 px; smaller photos, smaller windows)."""
    window_step: int = 2
    """Pixels between window samples (ACMH's 2: 4 x 4 samples over 7 x 7 pixels)."""
    sigma_color: float = 0.2
    """Bilateral weight of intensity differences in the window (intensities in [0, 1])."""
    num_best_views: int = 2
    """A hypothesis costs the mean of its best sources' costs: occluded and wrong sources are left out."""
    num_levels: int = 2
    """Pyramid levels of the photometric pass, each half the size of the next: coarse levels see more of a low-contrast wall in a window, and cost a quarter."""
    num_iterations: int = 3
    """Red-black sweeps of the photometric pass at the coarsest level (COLMAP: 5 sweeps of 4 directions, at one level)."""
    fine_iterations: int = 1
    """Red-black sweeps at each finer level, started from the level below."""
    geometric_iterations: int = 1
    """Sweeps of the geometric pass, started from the photometric maps; 0 skips it (filter only)."""
    far_distance: int = 11
    """Farthest pixel the propagation takes a plane from along each direction (ACMH: 11)."""
    depth_perturbation: float = 0.1
    """Relative depth perturbation of the first refinement, halved each sweep."""
    normal_perturbation: float = 0.3
    """Normal perturbation (a random vector of this scale added) of the first refinement, halved each sweep."""
    geometric_weight: float = 0.3
    """Weight of the forward-backward reprojection error (pixels) in the geometric pass's cost."""
    geometric_max_error: float = 3.0
    """Pixels at which that error stops counting more."""
    filter_min_ncc: float = 0.1
    """A source agrees only where its window matches at least this well."""
    filter_min_triangulation_angle: float = 3.0
    """Degrees; a source agrees only from at least this far apart."""
    filter_min_num_consistent: int = 1
    """Sources that must agree for a pixel to keep its depth (COLMAP: 2; fusion's two pixels check it again; docs/dense.md)."""
    filter_max_reprojection_error: float = 1.0
    """Pixels; a source agrees where its own depth maps back within this."""
    filter_min_plane_support: int = 6
    """Neighbours (of the 24 around a pixel) whose depth must lie on the pixel's plane for it to keep its depth: the sky's scattered depths go (COLMAP has no such filter: 0; docs/dense.md)."""
    fusion_min_num_pixels: int = 2
    """Pixels (of all photos) that must agree for a fused point (COLMAP: 5; at 400 px few photos see a spot: docs/dense.md)."""
    fusion_max_reproj_error: float = 0.5
    """Pixels (COLMAP: 2 at up to 2000 px; a quarter of it at 400 px)."""
    fusion_max_depth_error: float = 0.01
    """Relative."""
    fusion_max_normal_error: float = 20.0
    """Degrees (COLMAP: 10; normals of 400 px PatchMatch are noisier: docs/dense.md)."""
    device: Literal["auto", "cpu", "cuda"] = "auto"
    """Where stereo runs; auto takes CUDA when torch has it."""
    seed: int = 0
    """Random planes of PatchMatch, so that a run repeats."""

    def check(self, flag_prefix: str = "") -> None:
        """A CpastUserError naming the flag (--{flag_prefix}name) for a value stereo cannot run with."""
        from cpast_studio.utils.errors import CpastUserError

        if self.filter_min_plane_support < 0:
            raise CpastUserError(f"--{flag_prefix}filter-min-plane-support must be 0 or more, got {self.filter_min_plane_support}.")
        positive = ("max_image_size", "max_source_images", "window_radius", "window_step", "num_best_views", "num_levels",
                    "filter_min_num_consistent", "fusion_min_num_pixels")
        for name in positive:
            if getattr(self, name) <= 0:
                raise CpastUserError(f"--{flag_prefix}{name.replace('_', '-')} must be positive, got {getattr(self, name)}.")
        for name in ("num_iterations", "fine_iterations", "geometric_iterations"):
            if getattr(self, name) < 0:
                raise CpastUserError(f"--{flag_prefix}{name.replace('_', '-')} must be 0 or more, got {getattr(self, name)}.")
        if self.window_step > self.window_radius:
            raise CpastUserError(f"--{flag_prefix}window-step {self.window_step} leaves a window of one pixel: make it at most "
                                 f"--{flag_prefix}window-radius {self.window_radius}.")

    def fusion_options(self):
        from cpast_dataparser.process_data.mvs.fusion import FusionOptions

        return FusionOptions(self.fusion_min_num_pixels, self.fusion_max_reproj_error, self.fusion_max_depth_error,
                             self.fusion_max_normal_error)


class DenseStereo:
    """Runs the passes described in the module docstring on one workspace."""

    def __init__(self, config: DenseStereoConfig):
        self.config = config

    def run(self, model_folder: Path, images_folder: Path, masks_folder: Optional[Path], dense: Path) -> int:
        """Write `dense` (see the module docstring) from a sparse model; the number of fused points."""
        from cpast_dataparser.process_data.mvs import fusion, undistortion
        from cpast_dataparser.process_data.mvs.stereo_passes import StereoPasses
        from cpast_studio.engine.distributed import select_device
        from cpast_studio.utils.progress import progress_bar

        config = self.config
        device = select_device(config.device)
        print(f"[dense 1/4] undistorting the photos into {dense} (at most {config.max_image_size} px)")
        undistortion.undistort_workspace(model_folder, images_folder, masks_folder, dense, config.max_image_size)
        passes = StereoPasses(dense, config, device)
        print(f"[dense 2/4] photometric PatchMatch on the {device.type.upper()}, {len(passes.views)} photos, up to {config.max_source_images} sources each")
        for index in progress_bar(range(len(passes.views)), "photometric stereo", unit="photo"):
            passes.photometric(index)
        print("[dense 3/4] geometric PatchMatch and the consistency filter")
        for index in progress_bar(range(len(passes.views)), "geometric stereo", unit="photo"):
            passes.geometric(index)
        print(f"[dense 4/4] stereo fusion into {dense / 'fused.ply'}")
        return fusion.fuse(dense, config.fusion_options())
