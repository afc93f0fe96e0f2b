"""Field base: what a model queries at the samples along its rays (nerfstudio's Field)."""

from __future__ import annotations

from typing import Dict

from torch import Tensor, nn

from cpast_studio.cameras.rays import RaySamples


class FieldHeadNames:
    """Names of a field's outputs, written once."""

    RGB = "rgb"  # [num_rays, num_samples, 3]
    DENSITY = "density"  # [num_rays, num_samples, 1]
    SDF = "sdf"  # [num_rays, num_samples, 1]
    GRADIENT = "gradient"  # [num_rays, num_samples, 3]: dSDF/dx
    FEATURE = "feature"  # [num_rays, num_samples, f]


class Field(nn.Module):
    """A function of space (and view direction) evaluated at ray samples."""

    def get_outputs(self, ray_samples: RaySamples, **kwargs) -> Dict[str, Tensor]:
        """Outputs at every sample, keyed by FieldHeadNames."""
        raise NotImplementedError

    def forward(self, ray_samples: RaySamples, **kwargs) -> Dict[str, Tensor]:
        return self.get_outputs(ray_samples, **kwargs)
