"""NeuS-W: the paper's backbone (NeuralRecon-W's NeuS with appearance embeddings)."""

from __future__ import annotations

import sys
from typing import Dict, List, Optional, Tuple

import torch
from torch import Tensor, nn

from cpast_method.fields.background_field import BackgroundField, background_distances
from cpast_method.fields.sdf_field import SDFField
from cpast_method.losses.color_loss import color_loss, relative_chroma_loss
from cpast_method.losses.eikonal_loss import eikonal_loss
from cpast_method.losses.free_space_loss import FreeSpaceSDFLoss
from cpast_method.losses.geometry_loss import PointCloudSDFLoss
from cpast_method.model_components.neus_rendering import neus_alphas, weights_from_alphas
from cpast_method.model_components.neus_sampler import NeuSSampler
from cpast_method.model_components.occupancy_grid import OccupancyGrid
from cpast_method.model_components.proposal_sampler import ProposalSampler, interlevel_loss
from cpast_method.models.neus_w_config import NeuSWModelConfig
from cpast_studio.cameras.rays import APPEARANCE_INDEX, RayBundle
from cpast_studio.data.batch import BatchKey
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.engine.callbacks import TrainingCallback, TrainingCallbackAttributes, TrainingCallbackLocation
from cpast_studio.fields.base_field import FieldHeadNames
from cpast_studio.models.base_model import Model
from cpast_studio.utils.errors import CpastUserError
from cpast_studio.utils.image_metrics import psnr


class OutputKey:
    RGB = "rgb"  # [num_rays, 3]
    ACCUMULATION = "accumulation"  # [num_rays, 1]: foreground opacity
    DEPTH = "depth"  # [num_rays, 1]
    NORMAL = "normal"  # [num_rays, 3], world-frame unit normals
    GRADIENTS = "gradients"  # [num_points, 3]: SDF gradients at the samples (for the eikonal term)
    WEIGHTS = "weights"  # [num_rays, num_samples, 1]: NeuS weights (internal: for the interlevel loss)
    INTERLEVEL_LOSS = "interlevel_loss"  # []: proposal sampling's loss, computed with the weights


class NeuSWModel(Model):
    config: NeuSWModelConfig

    def populate_modules(self) -> None:
        config = self.config
        self.field = SDFField(config.sdf_field, num_images=self.num_train_data)
        self.camera_optimizer = config.camera_optimizer.setup(
            num_cameras=self.num_train_data, camera_to_worlds=self.metadata.get(MetadataKey.CAMERA_TO_WORLDS)
        )
        self.sampler = NeuSSampler(config.num_samples, config.num_importance, config.num_upsample_steps)
        self.proposal_sampler: Optional[ProposalSampler] = None
        if config.sampler == "proposal":
            self.proposal_sampler = ProposalSampler(config.num_proposal_samples, config.num_samples)
        self.background: Optional[BackgroundField] = None
        if config.background_model == "nerf++":
            self.background = BackgroundField(
                config.sdf_field.appearance_embedding_dim, config.background_num_layers, config.background_hidden_dim
            )
        self.cos_anneal_ratio = 1.0 if config.cos_anneal_end == 0 else 0.0
        self._warn_if_no_dense_points()
        self.geometry_loss = self._build_geometry_loss()
        self.free_space_loss = self._build_free_space_loss()
        self.occupancy_grid = self._build_occupancy_grid()

    def _point_cloud(self, kind: str):
        """The dense fused points (kind "dense") or the SfM points; the SfM points stand in where
        the workspace has no dense ones (archives without a GPU for stereo: see _warn_if_no_dense_points)."""
        dense = self.metadata.get(MetadataKey.DENSE_POINTS) if kind == "dense" else None
        return dense if dense is not None else self.metadata.get(MetadataKey.SPARSE_POINTS)

    def _warn_if_no_dense_points(self) -> None:
        uses_dense = self.config.geometry_loss == "dense" or (self.config.occupancy_grid and self.config.occupancy_grid_seed == "dense")
        if uses_dense and self.metadata.get(MetadataKey.DENSE_POINTS) is None:
            where = self.metadata.get(MetadataKey.DENSE_POINTS_PATH, "dense/fused.ply")
            print(f"warning: {where}: not found; the sparse SfM points stand in for the dense ones "
                  "(dense points: fused.ply and fused.ply.vis from COLMAP's stereo fusion)", file=sys.stderr)

    def _build_geometry_loss(self) -> Optional[PointCloudSDFLoss]:
        if self.config.geometry_loss == "none":
            return None
        points = self._point_cloud(self.config.geometry_loss)
        return PointCloudSDFLoss(
            points, self.config.geometry_loss_mult, self.config.geometry_loss_num_points, self.config.geometry_loss_learnable,
            self.config.geometry_loss_points_from,
        )

    def _build_free_space_loss(self) -> Optional[FreeSpaceSDFLoss]:
        if self.config.free_space_loss_mult <= 0:
            return None
        if self.config.geometry_loss == "none":
            raise CpastUserError("--pipeline.model.free-space-loss-mult needs --pipeline.model.geometry-loss sparse or dense: "
                                 "it carves space in front of those points")
        return FreeSpaceSDFLoss(
            self._point_cloud(self.config.geometry_loss), self.metadata[MetadataKey.CAMERA_TO_WORLDS][:, :, 3], self.scene_box,
            self.config.free_space_loss_mult, self.config.free_space_loss_num_samples, self.config.free_space_loss_margin,
            self.config.geometry_loss_points_from,
        )

    def _build_occupancy_grid(self) -> Optional[OccupancyGrid]:
        if not self.config.occupancy_grid or self.config.sampler != "neus":
            return None
        grid = OccupancyGrid(self.config.occupancy_grid_resolution, self.scene_box.sphere_radius)
        points = self._point_cloud(self.config.occupancy_grid_seed)
        if points is not None:
            grid.seed(points.positions)
        return grid

    def get_param_groups(self) -> Dict[str, List[nn.Parameter]]:
        groups = {"fields": list(self.field.parameters())}
        if self.geometry_loss is not None:
            groups["fields"] += list(self.geometry_loss.parameters())
        if self.background is not None:
            groups["field_background"] = list(self.background.parameters())
        if self.proposal_sampler is not None:
            groups["proposal_networks"] = list(self.proposal_sampler.parameters())
        if self.camera_optimizer.enabled:
            groups["camera_opt"] = list(self.camera_optimizer.parameters())
        return groups

    def get_training_callbacks(self, attributes: TrainingCallbackAttributes) -> List[TrainingCallback]:
        def set_cos_anneal(step: int) -> None:
            self.cos_anneal_ratio = 1.0 if self.config.cos_anneal_end == 0 else min(1.0, step / self.config.cos_anneal_end)

        callbacks = [TrainingCallback([TrainingCallbackLocation.BEFORE_TRAIN_ITERATION], set_cos_anneal)]
        if self.occupancy_grid is not None:
            callbacks.append(TrainingCallback([TrainingCallbackLocation.BEFORE_TRAIN_ITERATION], self._maybe_refresh_grid))
        return callbacks

    def _maybe_refresh_grid(self, step: int) -> None:
        since_warmup = step - self.config.occupancy_grid_warmup
        if since_warmup >= 0 and since_warmup % self.config.occupancy_grid_refresh_every == 0:
            self.occupancy_grid.refresh(self.field.sdf, self.config.occupancy_grid_threshold)

    def _appearance_indices(self, ray_bundle: RayBundle) -> Optional[Tensor]:
        """Training rays use their photo's embedding; rendering uses the average (as the paper),
        or the photo a viewer asks for."""
        if self.training:
            return ray_bundle.camera_indices[:, 0]
        return ray_bundle.metadata.get(APPEARANCE_INDEX)

    def _sample(self, ray_bundle: RayBundle, nears: Tensor, fars: Tensor):
        """Intervals inside the sphere (RaySamples), and the proposal levels if any."""
        origins, directions = ray_bundle.origins, ray_bundle.directions
        if self.proposal_sampler is not None:
            edges, levels = self.proposal_sampler(origins, directions, nears, fars, perturb=self.training)
            return ray_bundle.samples_between(edges[:, :-1, None], edges[:, 1:, None]), levels
        if self.occupancy_grid is None:
            z_vals = self.sampler.uniform_distances(nears, fars, perturb=self.training)
            spacing = (fars - nears) / self.config.num_samples  # [r, 1]
        else:
            z_vals, spacing = self.occupancy_grid.sample_distances(origins, directions, nears, fars, self.config.num_samples, self.training)
        z_vals = self.sampler.upsample(origins, directions, z_vals, self.field.sdf)
        deltas = torch.cat([z_vals[:, 1:] - z_vals[:, :-1], spacing], dim=-1)[..., None]  # [r, s, 1]
        if self.occupancy_grid is not None:  # an interval over skipped space: cut to the widest that stratified samples leave
            deltas = torch.minimum(deltas, 2.0 * spacing[..., None])
        return ray_bundle.samples_between(z_vals[..., None], z_vals[..., None] + deltas), []

    def get_outputs(self, ray_bundle: RayBundle) -> Dict[str, Tensor]:
        if self.training:  # rendering (eval photos, viewer) keeps the given poses, as nerfstudio's
            ray_bundle = self.camera_optimizer.apply_to_raybundle(ray_bundle)
        nears, fars = self.scene_box.near_far_in_sphere(ray_bundle.origins, ray_bundle.directions)
        ray_samples, proposal_levels = self._sample(ray_bundle, nears, fars)
        outputs = self._render_foreground(ray_samples, self._appearance_indices(ray_bundle))
        background_rgb = self._render_background(ray_bundle, fars)
        outputs[OutputKey.RGB] = outputs[OutputKey.RGB] + (1.0 - outputs[OutputKey.ACCUMULATION]) * background_rgb
        if proposal_levels and self.training:
            edges = torch.cat([ray_samples.starts[..., 0], ray_samples.ends[:, -1:, 0]], dim=-1)
            outputs[OutputKey.INTERLEVEL_LOSS] = interlevel_loss(edges, outputs.pop(OutputKey.WEIGHTS)[..., 0], proposal_levels)
        outputs.pop(OutputKey.WEIGHTS, None)
        return outputs

    def _render_foreground(self, ray_samples, appearance_indices: Optional[Tensor]) -> Dict[str, Tensor]:
        field_outputs = self.field(ray_samples, appearance_indices=appearance_indices, create_graph=self.training)
        gradients = field_outputs[FieldHeadNames.GRADIENT]  # [r, s, 3]
        alphas = neus_alphas(
            field_outputs[FieldHeadNames.SDF],
            gradients,
            ray_samples.expanded_directions(),
            ray_samples.deltas,
            self.field.inverse_deviation(),
            self.cos_anneal_ratio,
        )
        weights = weights_from_alphas(alphas)  # [r, s, 1]
        normals = nn.functional.normalize(gradients, dim=-1)
        return {
            OutputKey.RGB: (weights * field_outputs[FieldHeadNames.RGB]).sum(dim=1),
            OutputKey.ACCUMULATION: weights.sum(dim=1),
            OutputKey.DEPTH: (weights * ray_samples.mid_distances).sum(dim=1),
            OutputKey.NORMAL: (weights * normals).sum(dim=1),
            OutputKey.GRADIENTS: gradients.reshape(-1, 3),
            OutputKey.WEIGHTS: weights,
        }

    def _render_background(self, ray_bundle: RayBundle, fars: Tensor) -> Tensor:  # -> [num_rays, 3]
        if self.background is None:
            return torch.zeros_like(ray_bundle.origins)
        num_samples = self.config.num_background_samples
        edges = background_distances(fars, num_samples, perturb=self.training)  # [r, s + 1]
        samples = ray_bundle.samples_between(edges[:, :-1, None], edges[:, 1:, None])
        positions = samples.positions().reshape(-1, 3)
        directions = samples.expanded_directions().reshape(-1, 3)
        indices = self._appearance_indices(ray_bundle)
        if indices is not None:
            indices = indices[:, None].expand(-1, num_samples).reshape(-1)
        appearance = self.field.appearance(indices, positions.shape[0])
        density, rgb = self.background(positions, directions, appearance)
        alphas = 1.0 - torch.exp(-density.reshape(-1, num_samples, 1) * samples.deltas)
        weights = weights_from_alphas(alphas)
        return (weights * rgb.reshape(-1, num_samples, 3)).sum(dim=1)

    def get_metrics_dict(self, outputs, batch) -> Dict[str, Tensor]:
        return {
            "psnr": psnr(outputs[OutputKey.RGB].detach()[None], batch[BatchKey.IMAGE][None]),  # rays as a 1 x n image
            "inv_s": self.field.inverse_deviation().detach(),
        }

    def get_loss_dict(self, outputs, batch, metrics_dict=None) -> Dict[str, Tensor]:
        losses = {
            "rgb_loss": color_loss(self.config.color_loss, outputs[OutputKey.RGB], batch[BatchKey.IMAGE], batch[BatchKey.IS_GRAY]),
        }
        if self.config.chroma_loss_mult > 0:
            losses["chroma_loss"] = self.config.chroma_loss_mult * relative_chroma_loss(
                outputs[OutputKey.RGB], batch[BatchKey.IMAGE], batch[BatchKey.IS_GRAY])
        if self.training and self.config.eikonal_loss_mult > 0:
            losses["eikonal_loss"] = self.config.eikonal_loss_mult * eikonal_loss(outputs[OutputKey.GRADIENTS])
        if OutputKey.INTERLEVEL_LOSS in outputs:
            losses["interlevel_loss"] = self.config.interlevel_loss_mult * outputs[OutputKey.INTERLEVEL_LOSS]
        if self.training and self.geometry_loss is not None:
            losses["geometry_loss"] = self.geometry_loss(self.field.sdf, batch[BatchKey.IMAGE_INDEX])
        if self.training and self.free_space_loss is not None:
            losses["free_space_loss"] = self.free_space_loss(self.field.sdf, batch[BatchKey.IMAGE_INDEX])
        if self.training:
            losses.update(self.camera_optimizer.get_loss_dict())
        return losses

    def get_image_metrics_and_images(self, outputs, batch) -> Tuple[Dict[str, float], Dict[str, Tensor]]:
        image = batch[BatchKey.IMAGE]  # [h, w, 3]
        rendered = outputs[OutputKey.RGB]
        metrics = {"psnr": float(psnr(rendered, image))}
        normal_image = (outputs[OutputKey.NORMAL] + 1.0) / 2.0
        return metrics, {"img": torch.cat([image, rendered], dim=1), "normal": normal_image}

    def surface_functions(self):
        def sdf_of(positions: Tensor) -> Tensor:
            return self.field.sdf(positions)

        def rgb_of(positions: Tensor) -> Tensor:
            # Looking along the inward normal, as a camera facing the surface would.
            sdf, features, gradients = self.field.sdf_features_gradients(positions, create_graph=False)
            directions = -nn.functional.normalize(gradients, dim=-1)
            return self.field.colors(positions, directions, gradients, features, None).detach()

        return sdf_of, rgb_of
