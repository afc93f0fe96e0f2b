"""Dense points for the dense geometry loss, in COLMAP's dense workspace (dense/): COLMAP's
PatchMatch stereo where pycolmap is built with CUDA, else multi-view stereo in torch
(cpast_dataparser/process_data/mvs), then COLMAP's stereo fusion either way."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Optional

from cpast_dataparser.process_data.mvs.dense_stereo import DenseStereoConfig
from cpast_studio.utils.pycolmap_import import pycolmap

SPARSE_GEOMETRY_FLAG = "--pipeline.model.geometry-loss sparse"


def can_run_dense_stereo() -> bool:
    """Whether pycolmap has COLMAP's (CUDA) PatchMatch stereo."""
    return bool(pycolmap.has_cuda)


def write_dense_points(output_dir: Path, model_folder: Path, images_folder: Path, masks_folder: Optional[Path],
                       stereo: DenseStereoConfig, verbose: bool = False) -> int:
    """output_dir/dense (fused.ply, fused.ply.vis, the undistorted model and depth maps) from a
    sparse model, built in a temporary folder and put in place when complete; the number of points.
    COLMAP's own log (lines per photo of undistortion and fusion) only when `verbose`."""
    from cpast_dataparser.process_data.dense_workspace import install_dense
    from cpast_dataparser.process_data.sfm import colmap_log

    with tempfile.TemporaryDirectory(prefix=".ns-process-data-dense-", dir=output_dir) as work_dir, colmap_log(verbose):
        dense = Path(work_dir) / "dense"
        if can_run_dense_stereo():
            num_points = colmap_dense_points(model_folder, images_folder, masks_folder, dense, stereo)
        else:
            num_points = stereo.setup().run(model_folder, images_folder, masks_folder, dense)
        install_dense(dense, output_dir)
    print(f"{num_points} dense points in {output_dir / 'dense' / 'fused.ply'} (+ fused.ply.vis)")
    return num_points


def colmap_dense_points(model_folder: Path, images_folder: Path, masks_folder: Optional[Path], dense: Path,
                        stereo: DenseStereoConfig) -> int:
    """COLMAP's route: undistortion, PatchMatch stereo with geometric consistency (GPU), fusion."""
    from cpast_dataparser.process_data.mvs import fusion, undistortion

    print(f"[dense 1/3] undistorting the posed photos into {dense}")
    undistortion.undistort_workspace(model_folder, images_folder, masks_folder, dense, stereo.max_image_size)
    print("[dense 2/3] PatchMatch stereo (GPU)")
    options = pycolmap.PatchMatchOptions()
    options.geom_consistency = True  # depth maps that agree between views: fewer floating points
    pycolmap.patch_match_stereo(str(dense), workspace_format="COLMAP", options=options)
    print(f"[dense 3/3] stereo fusion into {dense / 'fused.ply'}")
    return fusion.fuse(dense, stereo.fusion_options())
