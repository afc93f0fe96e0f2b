"""Config of the COLMAP dataparser, and its registration (entry-point group
`nerfstudio.dataparser_configs`, name `cpast-colmap`: nerfstudio has a `colmap` of its own).
Torch-free, so `ns-train --help` stays fast."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import List, Literal, Optional, Tuple

from cpast_studio.configs.base_config import Target
from cpast_studio.data.dataparsers.base_dataparser import DataParserConfig
from cpast_studio.plugins.registry import DataParserSpecification


@dataclass
class ColmapDataParserConfig(DataParserConfig):
    """COLMAP dataset (as written by `ns-process-data images` or COLMAP itself), or a Heritage-Recon scene (NeuralRecon-W's)."""

    _target: Target = "cpast_dataparser.colmap_dataparser:ColmapDataParser"
    layout: Literal["auto", "colmap", "heritage-recon"] = "auto"
    """auto: heritage-recon when dense/images lies beside a <scene>.tsv or config.yaml (and no images/), else colmap."""
    colmap_path: Optional[Path] = None
    """Sparse model folder, relative to data; None searches sparse/0, sparse, dense/sparse (the usual places)."""
    images_path: Optional[Path] = None
    """Photos folder, relative to data; None: images (where COLMAP and ns-process-data put them), dense/images for heritage-recon."""
    masks_path: Path = Path("masks")
    """Masks folder (masks/<image name>.png or masks/<stem>.png, 0 = ignore); 'masks' is COLMAP's layout (heritage-recon: semantic_maps/)."""
    mask_labels: List[str] = field(default_factory=lambda: ["person", "car", "bicycle", "minibike"])
    """heritage-recon: ADE20K classes of semantic_maps/<stem>.npz left out of training (NeuralRecon-W's ray mask list); empty masks nothing."""
    dense_points_path: Path = Path("dense/fused.ply")
    """Dense point cloud, relative to data; dense/fused.ply is where `colmap stereo_fusion` writes it."""
    dense_visibility_path: Optional[Path] = None
    """Visibility of the dense points; None takes <dense_points_path>.vis, COLMAP's own name for it."""
    dense_model_path: Optional[Path] = None
    """Model whose image order fused.ply.vis uses; None takes dense/sparse if present (the undistorted model fusion ran on), else the sparse model."""
    dense_max_points_per_image: int = 200_000
    """An image whose .vis list is longer keeps every k-th point (0: all): the geometry losses draw a few thousand points a step from one list, and lists of millions (fusion listing every image that sees a point) would only cost memory, 4 bytes an entry."""
    max_image_size: int = 400
    """Longest image side in pixels (never upscaled; 0 keeps full size): archival scans carry little detail beyond this, and it keeps training fast."""
    gray_image_names: List[str] = field(default_factory=list)
    """Images to treat as gray whatever the detector says (COLMAP image names); empty trusts the detector."""
    color_image_names: List[str] = field(default_factory=list)
    """Images to treat as color whatever the detector says (COLMAP image names); empty trusts the detector."""
    eval_image_names: List[str] = field(default_factory=list)
    """Images held out for evaluation (COLMAP image names); empty uses eval_every_n."""
    train_image_names: List[str] = field(default_factory=list)
    """Train on these images only (COLMAP image names; e.g. a 10-view subset); empty trains on every non-eval image."""
    eval_every_n: int = 0
    """Every n-th image (from the first) is an eval image; 0 trains on all, as archival photo sets are too small to spare views (heritage-recon: the tsv's split)."""
    train_subset: int = 0
    """Train on this many of the training images (the paper's 10 and 90), drawn with selection_seed, one in color at least; 0 trains on all."""
    gray_fraction: float = 0.0
    """Share of the color training images read as luminance only (the paper's 0.9), drawn with selection_seed; below 1, one stays in color."""
    selection_seed: int = 0
    """Seed of the train_subset and gray_fraction draws (the chosen names go to the run's dataparser_images.json)."""
    scene_center: Optional[Tuple[float, float, float]] = None
    """Center of the scene sphere in COLMAP world units; None takes config.yaml's origin (heritage-recon), else the median of the well-triangulated sparse points."""
    scene_radius: Optional[float] = None
    """Radius of the scene sphere in COLMAP world units (used as is, no margin); None takes config.yaml's radius (heritage-recon), else derives it from the sparse points."""
    scene_radius_percentile: float = 0.99
    """Share of the sparse points the sphere must reach before the margin (far outliers, past Tukey's fence, left out): 0.95 cut the generated chapel's spire (docs/cpast_fast_defaults.md)."""
    scene_radius_margin: float = 1.1
    """Factor on that radius: 10% room for the surfaces beyond the sampled points (roofs, edges seen by few images)."""
    cache: bool = True
    """Keep the gray flags and the dense points' per-image lists in <data>/cpast_cache/, so the next run on this workspace reads them back (a changed file is read again)."""
    orient_up: bool = True
    """Rotate the scene so that the cameras' average up direction is +z, so meshes stand upright in viewers."""


colmap_dataparser = DataParserSpecification(
    config=ColmapDataParserConfig(),
    description="COLMAP dataset: sparse model, photos, optional masks and dense fused.ply points; or a Heritage-Recon scene.",
)
