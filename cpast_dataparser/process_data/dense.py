"""Dense points for the dense geometry loss: COLMAP's undistortion, PatchMatch stereo and
stereo fusion, which pycolmap runs only when it is built with CUDA."""

from __future__ import annotations

from pathlib import Path

from cpast_studio.utils.pycolmap_import import pycolmap

SPARSE_GEOMETRY_FLAG = "--pipeline.model.geometry-loss sparse"


def can_run_dense_stereo() -> bool:
    return bool(pycolmap.has_cuda)


def dense_points(output_dir: Path, max_image_size: int) -> Path:
    """dense/fused.ply and dense/fused.ply.vis from the model in sparse/0, through COLMAP's
    undistorted workspace dense/ (images/, sparse/: the image order of the .vis file, stereo/)."""
    dense = output_dir / "dense"
    print(f"[dense 1/3] undistorting the posed photos into {dense}")
    undistortion = pycolmap.UndistortCameraOptions()
    undistortion.max_image_size = max_image_size
    pycolmap.undistort_images(str(dense), str(output_dir / "sparse" / "0"), str(output_dir / "images"),
                              output_type="COLMAP", undistort_options=undistortion)
    print("[dense 2/3] PatchMatch stereo (GPU)")
    stereo = pycolmap.PatchMatchOptions()
    stereo.geom_consistency = True  # depth maps that agree between views: fewer floating points
    pycolmap.patch_match_stereo(str(dense), workspace_format="COLMAP", options=stereo)
    fused = dense / "fused.ply"
    print(f"[dense 3/3] stereo fusion into {fused}")
    pycolmap.stereo_fusion(str(fused), str(dense), workspace_format="COLMAP", input_type="geometric", output_type="ply")
    return fused


def dense_points_note(output_dir: Path) -> str:
    """What to do without CUDA: one paragraph."""
    return (
        f"note: no dense points written: this pycolmap has no CUDA, and dense stereo needs a GPU. Dense points "
        f"({output_dir / 'dense' / 'fused.ply'} and fused.ply.vis, for the dense geometry loss of cpast and "
        "cpast-fast) can be made on a GPU machine with COLMAP (image_undistorter into dense/, patch_match_stereo, "
        "stereo_fusion) or with Metashape (its dense cloud as fused.ply, with the photos that see each point in "
        f"fused.ply.vis). Without them, training uses the sparse geometry loss (on the SfM points; "
        f"{SPARSE_GEOMETRY_FLAG} says so explicitly)."
    )
