"""The region of the normalized scene that is reconstructed."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor


@dataclass
class SceneBox:
    """An axis-aligned box; with sphere_radius, the foreground is the sphere of that radius at the
    origin (NeuS / NeuralRecon-W style), and everything outside it is background."""

    aabb: Tensor  # [2, 3]: min and max corner
    sphere_radius: float = 1.0

    def near_far_in_sphere(self, origins: Tensor, directions: Tensor, min_near: float = 0.0):
        """Ray distances where rays enter and leave the foreground sphere: 2 x [num_rays, 1].

        Rays that miss the sphere get near = far at the closest approach."""
        closest = -(origins * directions).sum(-1, keepdim=True)  # distance to closest point
        squared_distance = (origins * origins).sum(-1, keepdim=True) - closest**2
        chord_squared = self.sphere_radius**2 - squared_distance
        hits = chord_squared > 0
        # sqrt only where the ray enters: sqrt'(0) is infinite, and a tangent ray (chord 0 in float32)
        # would give the camera optimizer, which differentiates this, a NaN
        half_chord = torch.where(hits, torch.sqrt(torch.where(hits, chord_squared, 1.0)), 0.0)
        nears = torch.clamp(closest - half_chord, min=min_near)
        fars = torch.clamp(closest + half_chord, min=min_near + 1e-4)
        return nears, fars
