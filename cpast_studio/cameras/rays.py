"""Rays and the samples taken along them."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Callable, Dict, Optional

from torch import Tensor

APPEARANCE_INDEX = "appearance_index"
"""RayBundle.metadata key: the photo whose appearance embedding renders these rays (long [num_rays]);
absent: the average embedding."""


@dataclass
class RaySamples:
    """Samples along a batch of rays, as intervals [starts, ends] of ray distance."""

    origins: Tensor  # [num_rays, 1, 3]
    directions: Tensor  # [num_rays, 1, 3], unit length
    starts: Tensor  # [num_rays, num_samples, 1]
    ends: Tensor  # [num_rays, num_samples, 1]
    camera_indices: Optional[Tensor] = None  # [num_rays, 1]

    @property
    def deltas(self) -> Tensor:  # [num_rays, num_samples, 1]
        return self.ends - self.starts

    @property
    def mid_distances(self) -> Tensor:  # [num_rays, num_samples, 1]
        return 0.5 * (self.starts + self.ends)

    def positions(self) -> Tensor:  # [num_rays, num_samples, 3]
        return self.origins + self.directions * self.mid_distances

    def expanded_directions(self) -> Tensor:  # [num_rays, num_samples, 3]
        return self.directions.expand(-1, self.starts.shape[1], -1)


@dataclass
class RayBundle:
    """A batch of rays in the normalized scene frame."""

    origins: Tensor  # [num_rays, 3]
    directions: Tensor  # [num_rays, 3], unit length
    camera_indices: Tensor  # [num_rays, 1], long: which image each ray comes from
    nears: Optional[Tensor] = None  # [num_rays, 1]
    fars: Optional[Tensor] = None  # [num_rays, 1]
    metadata: Dict[str, Tensor] = field(default_factory=dict)

    def __len__(self) -> int:
        return self.origins.shape[0]

    def __getitem__(self, index) -> "RayBundle":
        def take(value):
            return None if value is None else value[index]

        return RayBundle(
            origins=self.origins[index],
            directions=self.directions[index],
            camera_indices=self.camera_indices[index],
            nears=take(self.nears),
            fars=take(self.fars),
            metadata={key: value[index] for key, value in self.metadata.items()},
        )

    def map(self, function: Callable[[Tensor], Tensor]) -> "RayBundle":
        """The bundle with `function` applied to each of its tensors."""
        def apply(value):
            return None if value is None else function(value)

        return RayBundle(
            origins=function(self.origins),
            directions=function(self.directions),
            camera_indices=function(self.camera_indices),
            nears=apply(self.nears),
            fars=apply(self.fars),
            metadata={key: function(value) for key, value in self.metadata.items()},
        )

    def to(self, device) -> "RayBundle":
        return self.map(lambda value: value.to(device))

    def samples_between(self, starts: Tensor, ends: Tensor) -> RaySamples:
        """Samples with the given per-ray intervals `[num_rays, num_samples, 1]`."""
        return RaySamples(
            origins=self.origins[:, None, :],
            directions=self.directions[:, None, :],
            starts=starts,
            ends=ends,
            camera_indices=self.camera_indices,
        )
