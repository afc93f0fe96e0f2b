"""NeuS-W field: an SDF MLP with geometric features and a color MLP with appearance embeddings."""

from __future__ import annotations

import math
from typing import Dict, List, Optional, Tuple

import torch
from torch import Tensor, nn

from cpast_method.fields.color_heads import LuminanceChromaHead, RGBHead
from cpast_method.fields.sdf_field_config import SDFFieldConfig
from cpast_studio.cameras.rays import RaySamples
from cpast_studio.field_components.encodings import FrequencyEncoding, HashEncoding
from cpast_studio.fields.base_field import Field, FieldHeadNames


def _fibonacci_directions(count: int) -> Tensor:  # [count, 3] unit vectors, evenly spread
    index = torch.arange(count, dtype=torch.float32) + 0.5
    polar = torch.acos(1.0 - 2.0 * index / count)
    azimuth = math.pi * (1.0 + math.sqrt(5.0)) * index
    return torch.stack([torch.cos(azimuth) * torch.sin(polar), torch.sin(azimuth) * torch.sin(polar), torch.cos(polar)], -1)


class SDFNetwork(nn.Module):
    """x -> (sdf, geometric feature), initialised to the SDF of a sphere."""

    def __init__(self, config: SDFFieldConfig):
        super().__init__()
        self.config = config
        if config.encoding == "hash":
            self.encoding = HashEncoding(
                num_levels=config.hash_num_levels,
                features_per_level=config.hash_features_per_level,
                log2_hashmap_size=config.hash_log2_size,
                base_resolution=config.hash_base_resolution,
                max_resolution=config.hash_max_resolution,
            )
        else:
            self.encoding = FrequencyEncoding(3, config.position_frequencies, include_input=False)
        self.input_dim = 3 + self.encoding.out_dim  # the raw position always leads the input
        dims = [self.input_dim] + [config.hidden_dim] * (config.num_layers - 1) + [1 + config.geometric_feature_dim]
        self.layers = nn.ModuleList()
        for index in range(len(dims) - 1):
            out_dim = dims[index + 1] - (self.input_dim if index + 1 in config.skip_layers else 0)
            layer = nn.Linear(dims[index], out_dim)
            if config.geometric_init:
                self._geometric_init(layer, index, len(dims) - 1)
            self.layers.append(layer)
        self.activation = nn.Softplus(beta=config.softplus_beta)
        if config.geometric_init:
            self._calibrate_to_sphere()
        if config.weight_norm:
            for index, layer in enumerate(self.layers):
                self.layers[index] = nn.utils.parametrizations.weight_norm(layer)

    def _geometric_init(self, layer: nn.Linear, index: int, num_linear: int) -> None:
        """SAL's initialisation: the network starts as |x| - init_radius (positive outside)."""
        out_dim, in_dim = layer.weight.shape
        if index == num_linear - 1:
            nn.init.normal_(layer.weight, mean=math.sqrt(math.pi) / math.sqrt(in_dim), std=1e-4)
            nn.init.constant_(layer.bias, -self.config.init_radius)
            return
        nn.init.constant_(layer.bias, 0.0)
        nn.init.normal_(layer.weight, 0.0, math.sqrt(2) / math.sqrt(out_dim))
        if index == 0:
            # Evenly spread directions instead of random ones: a sum of ReLU(d . x) over evenly
            # spread d is close to c |x|, so even a narrow first layer starts as a round sphere.
            layer.weight.data[:, :3] = _fibonacci_directions(out_dim) * math.sqrt(2 * 3 / out_dim)
            layer.weight.data[:, 3:] = 0.0  # encoding starts silent: only x shapes the sphere
        elif index in self.config.skip_layers:
            layer.weight.data[:, -(self.input_dim - 3) :] = 0.0

    @torch.no_grad()
    def _calibrate_to_sphere(self) -> None:
        """Rescale the SDF output so that it matches |x| - init_radius in least squares inside
        the unit ball: the random init is only proportional to |x| on average."""
        generator = torch.Generator().manual_seed(0)
        directions = nn.functional.normalize(torch.randn(4096, 3, generator=generator), dim=-1)
        positions = directions * torch.rand(4096, 1, generator=generator) ** (1 / 3)
        last = self.layers[-1]
        raw = self(positions)[0][:, 0] - last.bias[0]  # [4096]
        target = positions.norm(dim=-1) - self.config.init_radius
        design = torch.stack([raw, torch.ones_like(raw)], dim=-1)
        scale, offset = torch.linalg.lstsq(design, target[:, None]).solution[:, 0]
        last.weight.mul_(scale)
        last.bias[0] = offset

    # float32 even under mixed precision: the zero level set and the eikonal gradient need it
    # (half precision keeps ~3 significant digits); the color MLP may run in half.

    def forward(self, positions: Tensor) -> Tuple[Tensor, Tensor]:  # [n, 3] -> [n, 1], [n, f]
        with torch.autocast(positions.device.type, enabled=False):
            positions = positions.float()
            return self.mlp(positions, self.encoding(positions))

    def forward_with_gradient(self, positions: Tensor, create_graph: bool) -> Tuple[Tensor, Tensor, Tensor]:
        """SDF [n, 1], features [n, f] and dSDF/dx [n, 3] (create_graph: differentiable, for
        the eikonal term), by the config's gradient_mode."""
        with torch.autocast(positions.device.type, enabled=False):
            if self.config.gradient_mode == "finite_difference":
                return self._finite_difference_gradient(positions.float())
            return self._analytic_gradient(positions.float(), create_graph)

    def _finite_difference_gradient(self, positions: Tensor) -> Tuple[Tensor, Tensor, Tensor]:
        """Central differences over 6 more SDF queries, in one batch; differentiable to first order."""
        step = self.config.finite_difference_step
        axes = torch.eye(3, device=positions.device, dtype=positions.dtype)
        offsets = torch.stack([axes, -axes], dim=1).reshape(6, 3) * step  # [6, 3]: +x, -x, +y, -y, +z, -z
        probes = (positions[None] + offsets[:, None]).reshape(-1, 3)  # [6 n, 3]
        sdf, features = self(torch.cat([positions, probes]))
        count = positions.shape[0]
        pairs = sdf[count:, 0].view(3, 2, count)
        gradients = ((pairs[:, 0] - pairs[:, 1]) / (2 * step)).t()  # [n, 3]
        return sdf[:count], features[:count], gradients

    def _analytic_gradient(self, positions: Tensor, create_graph: bool) -> Tuple[Tensor, Tensor, Tensor]:
        """Autograd through the MLP, then the encoding's own spatial vector-Jacobian product
        (the hash grid's is hand-written)."""
        with torch.enable_grad():
            positions = positions.detach().requires_grad_(True)
            encoded, spatial_vjp = self.encoding.encode_with_spatial_vjp(positions)
            sdf, features = self.mlp(positions, encoded)
            direct, through_encoding = torch.autograd.grad(sdf, [positions, encoded], torch.ones_like(sdf), create_graph=create_graph)
            gradients = direct + spatial_vjp(through_encoding, create_graph)
        return sdf, features, gradients

    def mlp(self, positions: Tensor, encoded: Tensor) -> Tuple[Tensor, Tensor]:  # [n, 3], [n, e] -> [n, 1], [n, f]
        inputs = torch.cat([positions, encoded], dim=-1)
        hidden = inputs
        for index, layer in enumerate(self.layers):
            if index in self.config.skip_layers:
                hidden = torch.cat([hidden, inputs], dim=-1) / math.sqrt(2)
            hidden = layer(hidden)
            if index < len(self.layers) - 1:
                hidden = self.activation(hidden)
        return hidden[:, :1], hidden[:, 1:]


class ColorNetwork(nn.Module):
    """(x, view direction, normal, feature, appearance) -> rgb in [0, 1] (NeuS-W's color MLP)."""

    def __init__(self, config: SDFFieldConfig):
        super().__init__()
        self.direction_encoding = FrequencyEncoding(3, config.direction_frequencies, include_input=True)
        in_dim = 3 + self.direction_encoding.out_dim + 3 + config.geometric_feature_dim + config.appearance_embedding_dim
        chroma_apart = config.color_output == "luminance_chroma" and not config.chroma_sees_appearance
        self.mlp = color_mlp(in_dim, config, out_dim=1 if chroma_apart else 3)
        # chroma (a, b) from the surface alone, the same for every photo and view (an albedo's
        # hue): learned from the few color photos, it cannot drift with their view directions
        surface_dim = 3 + 3 + config.geometric_feature_dim  # position, normal, feature
        self.chroma_mlp = color_mlp(surface_dim, config, out_dim=2) if chroma_apart else None
        self.head = LuminanceChromaHead() if config.color_output == "luminance_chroma" else RGBHead()
        if config.color_output == "luminance_chroma":  # chroma starts at exactly zero: gray
            chroma_layer, rows = (self.chroma_mlp[-1], slice(None)) if chroma_apart else (self.mlp[-1], slice(1, None))
            nn.init.zeros_(chroma_layer.weight[rows])
            nn.init.zeros_(chroma_layer.bias[rows])

    def forward(self, positions, directions, normals, features, appearance) -> Tensor:  # [n, ...] -> [n, 3]
        inputs = torch.cat([positions, self.direction_encoding(directions), normals, features, appearance], dim=-1)
        raw = self.mlp(inputs)  # [n, 3], or [n, 1]: luminance only
        if self.chroma_mlp is not None:
            raw = torch.cat([raw, self.chroma_mlp(torch.cat([positions, normals, features], dim=-1))], dim=-1)
        return self.head(raw)


def color_mlp(in_dim: int, config: SDFFieldConfig, out_dim: int) -> nn.Sequential:
    dims = [in_dim] + [config.hidden_dim_color] * (config.num_layers_color - 1) + [out_dim]
    layers: List[nn.Module] = []
    for index in range(len(dims) - 1):
        layers.append(nn.Linear(dims[index], dims[index + 1]))
        if index < len(dims) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class SDFField(Field):
    """The foreground field of NeuS-W: SDF, color, appearance embeddings and NeuS's deviation."""

    def __init__(self, config: SDFFieldConfig, num_images: int):
        super().__init__()
        self.config = config
        self.sdf_network = SDFNetwork(config)
        self.color_network = ColorNetwork(config)
        self.appearance_embedding = nn.Embedding(num_images, config.appearance_embedding_dim)
        nn.init.normal_(self.appearance_embedding.weight, 0.0, 0.01)
        self.variance = nn.Parameter(torch.tensor(config.init_variance))

    def inverse_deviation(self) -> Tensor:  # [] NeuS's s, the sharpness of the surface
        return torch.exp(self.variance * 10.0).clamp(1e-6, 1e6)

    def sdf(self, positions: Tensor) -> Tensor:  # [n, 3] -> [n, 1]
        return self.sdf_network(positions)[0]

    def sdf_features_gradients(self, positions: Tensor, create_graph: bool) -> Tuple[Tensor, Tensor, Tensor]:
        """SDF [n, 1], features [n, f] and dSDF/dx [n, 3] (create_graph for the eikonal loss)."""
        return self.sdf_network.forward_with_gradient(positions, create_graph)

    def appearance(self, image_indices: Optional[Tensor], count: int) -> Tensor:  # -> [count, a]
        """Embeddings of the given images, or the average embedding (inference, as the paper)."""
        if image_indices is None:
            return self.appearance_embedding.weight.mean(dim=0, keepdim=True).expand(count, -1)
        return self.appearance_embedding(image_indices)

    def colors(self, positions, directions, gradients, features, image_indices: Optional[Tensor]) -> Tensor:
        normals = nn.functional.normalize(gradients, dim=-1)
        appearance = self.appearance(image_indices, positions.shape[0])
        return self.color_network(positions, directions, normals, features, appearance)

    def get_outputs(self, ray_samples: RaySamples, appearance_indices: Optional[Tensor] = None, create_graph: bool = False) -> Dict[str, Tensor]:
        """SDF, gradient, feature and rgb at every sample; `appearance_indices` [num_rays] picks
        each ray's photo embedding (None: the average one); `create_graph` for the eikonal term."""
        num_rays, num_samples = ray_samples.starts.shape[:2]
        positions = ray_samples.positions().reshape(-1, 3)
        directions = ray_samples.expanded_directions().reshape(-1, 3)
        sdf, features, gradients = self.sdf_features_gradients(positions, create_graph=create_graph)
        if appearance_indices is not None:
            appearance_indices = appearance_indices[:, None].expand(-1, num_samples).reshape(-1)
        rgb = self.colors(positions, directions, gradients, features, appearance_indices)
        outputs = {FieldHeadNames.SDF: sdf, FieldHeadNames.GRADIENT: gradients, FieldHeadNames.FEATURE: features, FieldHeadNames.RGB: rgb}
        return {name: value.reshape(num_rays, num_samples, -1) for name, value in outputs.items()}
