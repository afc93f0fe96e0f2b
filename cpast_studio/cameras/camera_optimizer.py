"""Pose (and focal length) refinement of the training photos while training, as nerfstudio's
camera optimizer: SfM poses of archival scans are a degree or two off (docs/sfm.md), and the
photometric error of every pixel constrains them where short feature tracks do not."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Literal, Optional

import torch
from torch import Tensor, nn

from cpast_studio.cameras.rays import RayBundle
from cpast_studio.configs.base_config import InstantiateConfig, Target


@dataclass
class CameraOptimizerConfig(InstantiateConfig):
    """Refine each training photo's pose while training (nerfstudio's SO3xR3)."""

    _target: Target = "cpast_studio.cameras.camera_optimizer:CameraOptimizer"
    mode: Literal["off", "SO3xR3"] = "off"
    """'off': poses as given (the demo's are exact); 'SO3xR3': a rotation and a translation per photo."""
    optimize_focal: bool = False
    """Also a focal-length scale per photo (as NeRF--): each archival scan has its own unknown focal length."""
    trans_l2_penalty: float = 1e-2
    """Weight of the mean translation length (nerfstudio's), so the poses drift only where the photos ask."""
    rot_l2_penalty: float = 1e-3
    """Weight of the mean rotation angle in radians (nerfstudio's)."""
    focal_l2_penalty: float = 1e-2
    """Weight of the mean squared log focal scale: squared, so that it does not pin the scales at 1 as a constant pull would under Adam."""


def skew(vectors: Tensor) -> Tensor:  # [n, 3] -> [n, 3, 3]
    x, y, z = vectors.unbind(-1)
    zero = torch.zeros_like(x)
    return torch.stack([zero, -z, y, z, zero, -x, -y, x, zero], dim=-1).reshape(-1, 3, 3)


def so3_exp(rotation_vectors: Tensor) -> Tensor:
    """Rotation matrices [n, 3, 3] of axis-angle vectors [n, 3] (Rodrigues; finite gradients at zero)."""
    angle_squared = (rotation_vectors**2).sum(-1)[:, None, None]
    small = angle_squared < 1e-8
    angle = torch.sqrt(torch.where(small, torch.ones_like(angle_squared), angle_squared))
    sin_over_angle = torch.where(small, 1.0 - angle_squared / 6.0, torch.sin(angle) / angle)
    one_minus_cos_over_angle2 = torch.where(small, 0.5 - angle_squared / 24.0, (1.0 - torch.cos(angle)) / angle**2)
    k = skew(rotation_vectors)
    identity = torch.eye(3, dtype=rotation_vectors.dtype, device=rotation_vectors.device).expand_as(k)
    return identity + sin_over_angle * k + one_minus_cos_over_angle2 * (k @ k)


class CameraOptimizer(nn.Module):
    """Per-photo corrections applied to training rays: a rotation about the camera centre and a
    translation in the world frame, and optionally a focal-length scale."""

    def __init__(self, config: CameraOptimizerConfig, num_cameras: int, camera_to_worlds: Optional[Tensor] = None):
        super().__init__()
        self.config = config
        self.enabled = config.mode != "off"
        if self.enabled:
            self.pose_adjustment = nn.Parameter(torch.zeros(num_cameras, 6))  # [translation, rotation vector]
        if self.enabled and config.optimize_focal:
            if camera_to_worlds is None:
                raise ValueError("a focal refinement needs the cameras' rotations")
            self.log_focal_scale = nn.Parameter(torch.zeros(num_cameras))
            self.register_buffer("camera_rotations", camera_to_worlds[:, :, :3].clone().float())  # [n, 3, 3]

    @property
    def optimizes_focal(self) -> bool:
        return hasattr(self, "log_focal_scale")

    def rotations(self) -> Tensor:  # [num_cameras, 3, 3], world frame
        return so3_exp(self.pose_adjustment[:, 3:])

    def translations(self) -> Tensor:  # [num_cameras, 3]
        return self.pose_adjustment[:, :3]

    @torch.no_grad()
    def focal_scales(self) -> Tensor:  # [num_cameras]: the focal length found over the given one
        return torch.exp(self.log_focal_scale) if self.optimizes_focal else torch.ones(self.pose_adjustment.shape[0])

    def apply_to_raybundle(self, ray_bundle: RayBundle) -> RayBundle:
        """The bundle with each ray's photo's correction applied (unchanged when off)."""
        if not self.enabled:
            return ray_bundle
        indices = ray_bundle.camera_indices[:, 0]
        directions = ray_bundle.directions  # [r, 3]
        if self.optimizes_focal:
            base = self.camera_rotations[indices]  # [r, 3, 3]
            in_camera = torch.einsum("rji,rj->ri", base, directions)  # R^T d
            scale = torch.exp(self.log_focal_scale[indices])[:, None]
            in_camera = torch.cat([in_camera[:, :2] / scale, in_camera[:, 2:]], dim=-1)
            directions = torch.einsum("rij,rj->ri", base, in_camera)
        directions = torch.einsum("rij,rj->ri", self.rotations()[indices], directions)
        return RayBundle(
            origins=ray_bundle.origins + self.translations()[indices],
            directions=nn.functional.normalize(directions, dim=-1),
            camera_indices=ray_bundle.camera_indices,
            nears=ray_bundle.nears,
            fars=ray_bundle.fars,
            metadata=ray_bundle.metadata,
        )

    def get_loss_dict(self) -> Dict[str, Tensor]:
        if not self.enabled:
            return {}
        config = self.config
        loss = (config.trans_l2_penalty * self.translations().norm(dim=-1).mean()
                + config.rot_l2_penalty * self.pose_adjustment[:, 3:].norm(dim=-1).mean())
        if self.optimizes_focal:
            loss = loss + config.focal_l2_penalty * (self.log_focal_scale**2).mean()
        return {"camera_opt_regularizer": loss}

    @torch.no_grad()
    def refined_camera_to_worlds(self, camera_to_worlds: Tensor) -> Tensor:
        """The given poses [n, 3, 4] (normalized frame) with the corrections: R' = dR R, c' = c + t."""
        if not self.enabled:
            return camera_to_worlds.clone()
        rotations = self.rotations().to(camera_to_worlds) @ camera_to_worlds[:, :, :3]
        centres = camera_to_worlds[:, :, 3] + self.translations().to(camera_to_worlds)
        return torch.cat([rotations, centres[:, :, None]], dim=-1)
