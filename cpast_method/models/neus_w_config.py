"""Config of the NeuS-W model (torch-free, so building configs stays fast)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Literal, Tuple

from cpast_method.fields.sdf_field_config import SDFFieldConfig
from cpast_studio.cameras.camera_optimizer import CameraOptimizerConfig
from cpast_studio.configs.base_config import Target
from cpast_studio.models.base_model_config import ModelConfig


@dataclass
class NeuSWModelConfig(ModelConfig):
    """NeuS-W (NeuralRecon-W): NeuS rendering of an SDF field with per-image appearance, inside
    the scene sphere, and a NeRF++ background outside it."""

    _target: Target = "cpast_method.models.neus_w:NeuSWModel"
    sdf_field: SDFFieldConfig = field(default_factory=SDFFieldConfig)
    """The foreground SDF + color field."""
    camera_optimizer: CameraOptimizerConfig = field(default_factory=CameraOptimizerConfig)
    """Refinement of the training photos' poses while training (off: poses as given)."""
    sampler: Literal["neus", "proposal"] = "neus"
    """'neus': NeuS's SDF-guided up-sampling; 'proposal': density proposal networks (neus-facto, as SDFStudio)."""
    num_proposal_samples: Tuple[int, ...] = (64, 32)
    """With the proposal sampler: samples per ray of each proposal network (nerfacto: 256, 96 on GPU)."""
    interlevel_loss_mult: float = 1.0
    """Weight of the interlevel loss that trains the proposal networks (nerfacto: 1.0)."""
    num_samples: int = 64
    """Uniform samples per ray inside the sphere (NeuS: 64); with the proposal sampler, the final samples."""
    num_importance: int = 64
    """Samples added by up-sampling near the zero level set (NeuS: 64)."""
    num_upsample_steps: int = 4
    """Rounds of up-sampling, each twice as sharp (NeuS: 4)."""
    occupancy_grid: bool = False
    """Skip empty space: uniform samples only in grid cells near the surface (NeuralRecon-W's voxel grid; neus sampler only); off so older runs keep their sampling."""
    occupancy_grid_resolution: int = 128
    """Cells per axis over the scene cube (a cell: 1/64 of the sphere's radius, finer than a sample spacing of 64 samples)."""
    occupancy_grid_seed: Literal["sparse", "dense"] = "sparse"
    """Points whose cells stay occupied whatever the SDF says: the SfM points (NeuralRecon-W), or the dense fused points."""
    occupancy_grid_warmup: int = 5000
    """Steps sampling the whole ray before the first refresh (the end of NeuS's learning-rate warm-up: the SDF has left its initial sphere)."""
    occupancy_grid_refresh_every: int = 1000
    """Steps between refreshes from the SDF (1% of training: the grid follows the surface as it moves)."""
    occupancy_grid_threshold: float = 1.0
    """A cell stays occupied where |SDF| at its center is below this many cell diagonals (twice the bound of an exact SDF)."""
    background_model: Literal["nerf++", "none"] = "nerf++"
    """What renders outside the scene sphere (sky, far buildings): NeRF++'s inverted sphere, or nothing (black)."""
    num_background_samples: int = 32
    """Samples per ray outside the sphere (NeuS: 32)."""
    background_hidden_dim: int = 128
    """Width of the background MLP (small: the background only needs to explain the sky)."""
    background_num_layers: int = 4
    """Depth of the background MLP."""
    eikonal_loss_mult: float = 0.1
    """Weight of the eikonal term (NeuS: 0.1)."""
    color_loss: Literal["rgb", "luminance"] = "rgb"
    """'rgb': gray photos as three equal channels (earlier practice); 'luminance': the paper's color appearance embedding loss."""
    chroma_loss_mult: float = 0.0
    """Weight of the color photos' chroma relative to their luminance, so slate and shadow learn their own hue (cpast: 0.1, docs/color.md); 0: off, as NeuS-W."""
    geometry_loss: Literal["none", "sparse", "dense"] = "none"
    """The paper's geometry loss on the points seen by one image of the batch: none, the sparse SfM points, or the dense fused points."""
    geometry_loss_mult: float = 0.1
    """lambda of the geometry loss (the paper: 0.1)."""
    geometry_loss_num_points: int = 4096
    """Points drawn per step (a fixed count, with replacement: the cost
    stays bounded and the step reads nothing back from the device)."""
    geometry_loss_points_from: Literal["one-image", "batch"] = "one-image"
    """Where the geometry loss draws its points: from one random image of the batch (the paper),
    or for each draw from a random ray's image (the whole scene is pulled at every step)."""
    free_space_loss_mult: float = 0.0
    """Weight of the free-space loss (not in the paper; 0: off): the SDF kept positive between each
    camera and the geometry loss's points it sees (needs geometry-loss sparse or dense)."""
    free_space_loss_num_samples: int = 4096
    """Positions drawn per step on camera-to-point segments (SDF only, no gradient of it: cheap)."""
    free_space_loss_margin: float = 0.02
    """Distance from the point, in scene units (sphere radius 1), where the segment stops: above
    the points' noise, so the surface they lie on is not carved."""
    geometry_loss_learnable: bool = False
    """Learn lambda (uncertainty weighting, starting at geometry-loss-mult) instead of keeping it fixed."""
    cos_anneal_end: int = 50000
    """Steps over which NeuS's cosine is annealed from relaxed to exact (NeuS: 50k)."""
