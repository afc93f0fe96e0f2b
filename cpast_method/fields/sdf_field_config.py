"""Config of the SDF field (kept free of torch so `ns-train --help` stays fast)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Tuple


@dataclass
class SDFFieldConfig:
    """SDF network with geometric features + color network with appearance embeddings (NeuS-W)."""

    encoding: Literal["frequency", "hash"] = "frequency"
    """Position encoding: 'frequency' is NeuS's (paper-sized MLPs, GPU); 'hash' is a hash grid with small MLPs (CPU)."""
    num_layers: int = 8
    """Layers of the SDF MLP (the paper: 8)."""
    hidden_dim: int = 512
    """Width of the SDF MLP (the paper: 512)."""
    skip_layers: Tuple[int, ...] = (4,)
    """Layers that see the encoded input again (NeuS: the middle layer)."""
    geometric_feature_dim: int = 256
    """Size of the geometric feature f passed to the color MLP (NeuS: 256)."""
    num_layers_color: int = 4
    """Layers of the color MLP (the paper: 4)."""
    hidden_dim_color: int = 256
    """Width of the color MLP (the paper: 256)."""
    color_output: Literal["rgb", "luminance_chroma"] = "rgb"
    """Color MLP output: 'rgb' sigmoids (NeuS-W); 'luminance_chroma' so that gray photos train luminance only and chroma comes from color photos (cpast)."""
    chroma_sees_appearance: bool = True
    """With luminance_chroma: whether chroma depends on the photo's appearance embedding (and the view); False gives chroma its own MLP of the surface point alone, so the average embedding of mostly gray photos cannot dilute it."""
    appearance_embedding_dim: int = 32
    """Per-image appearance embedding size (SDFStudio's neus-w: 32)."""
    position_frequencies: int = 6
    """Frequencies of the position encoding (NeuS: 6)."""
    direction_frequencies: int = 4
    """Frequencies of the view-direction encoding (NeuS: 4)."""
    hash_num_levels: int = 16
    """Hash grid levels (instant-ngp: 16)."""
    hash_features_per_level: int = 2
    """Features per level (instant-ngp: 2)."""
    hash_log2_size: int = 19
    """log2 of the entries per level (instant-ngp: 19)."""
    hash_base_resolution: int = 16
    """Coarsest grid resolution (instant-ngp: 16)."""
    hash_max_resolution: int = 2048
    """Finest grid resolution over the unit cube (instant-ngp: 2048)."""
    gradient_mode: Literal["analytic", "finite_difference"] = "analytic"
    """dSDF/dx for normals and the eikonal term: 'analytic' is exact and the fastest on the CPU hash grid (its double backward is hand-written); 'finite_difference' takes central differences over 6 more SDF queries (about 3x the analytic step's cost there), first order only, and smooths over one step, which spreads the eikonal term over more grid cells (Neuralangelo, instant-nsr-pl)."""
    finite_difference_step: float = 0.004
    """Step of the central differences in the normalized frame: about one cell of the finest level of the CPU hash grid (2 / 512), as Neuralangelo ties it to the grid."""
    geometric_init: bool = True
    """Start from a sphere SDF so rays see a surface from step one (SAL / NeuS)."""
    init_radius: float = 0.5
    """Radius of the initial sphere, inside the unit scene sphere."""
    softplus_beta: float = 100.0
    """Softplus sharpness of the SDF MLP (NeuS: 100, close to ReLU but smooth)."""
    weight_norm: bool = True
    """Weight normalization of the SDF MLP (NeuS: on)."""
    init_variance: float = 0.3
    """Initial NeuS variance; inverse standard deviation is exp(10 * variance) (NeuS: 0.3)."""
