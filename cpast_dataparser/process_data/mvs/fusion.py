"""COLMAP's stereo fusion (it runs on the CPU in every pycolmap build): the filtered depth and
normal maps (`stereo/*/<name>.geometric.bin`) into `fused.ply` and `fused.ply.vis`.

A pixel joins a point where its depth, seen from the photos that see the point, is within
`max_depth_error` (relative) and `max_reproj_error` pixels of the point, and its normal within
`max_normal_error` degrees; a point needs `min_num_pixels` such pixels. fused.ply is binary
little-endian with float x, y, z, nx, ny, nz and uchar red, green, blue; fused.ply.vis lists the
images of each point by their position in the undistorted model (image_id order)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from cpast_studio.utils.pycolmap_import import pycolmap


@dataclass
class FusionOptions:
    min_num_pixels: int
    max_reproj_error: float
    max_depth_error: float
    max_normal_error: float


def fuse(dense: Path, options: FusionOptions) -> int:
    """Write dense/fused.ply and dense/fused.ply.vis; the number of points."""
    fusion = pycolmap.StereoFusionOptions()
    fusion.min_num_pixels = options.min_num_pixels
    fusion.max_reproj_error = options.max_reproj_error
    fusion.max_depth_error = options.max_depth_error
    fusion.max_normal_error = options.max_normal_error
    if (dense / "masks").is_dir():
        fusion.mask_path = str(dense / "masks")
    fused = pycolmap.stereo_fusion(str(dense / "fused.ply"), str(dense), workspace_format="COLMAP", input_type="geometric",
                                   options=fusion, output_type="PLY")
    return fused.num_points3D()
