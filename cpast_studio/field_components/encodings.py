"""Position encodings: NeRF's frequency encoding and a pure-torch multiresolution hash grid
with hand-written gradients (double-differentiable for the eikonal term)."""

from __future__ import annotations

import math
from typing import Callable, NamedTuple, Tuple

import torch
from torch import Tensor, nn


# grad_features [n, out_dim], create_graph -> grad_features . d features / d positions [n, 3]
SpatialVJP = Callable[[Tensor, bool], Tensor]


class FrequencyEncoding(nn.Module):
    """x -> [x, sin(2^k x), cos(2^k x)] for k < num_frequencies (NeRF / NeuS)."""

    def __init__(self, in_dim: int, num_frequencies: int, include_input: bool = True):
        super().__init__()
        self.in_dim = in_dim
        self.num_frequencies = num_frequencies
        self.include_input = include_input
        self.register_buffer("frequencies", 2.0 ** torch.arange(num_frequencies), persistent=False)

    @property
    def out_dim(self) -> int:
        return self.in_dim * (2 * self.num_frequencies + int(self.include_input))

    def forward(self, x: Tensor) -> Tensor:  # [..., in_dim] -> [..., out_dim]
        scaled = (x[..., None] * self.frequencies).flatten(-2)  # [..., in_dim * num_frequencies]
        parts = [torch.sin(scaled), torch.cos(scaled)]
        if self.include_input:
            parts.insert(0, x)
        return torch.cat(parts, dim=-1)

    def encode_with_spatial_vjp(self, positions: Tensor) -> Tuple[Tensor, SpatialVJP]:
        """Features, differentiable in nothing but a private copy of the positions, and their
        spatial vector-Jacobian product (autograd's), as HashEncoding.encode_with_spatial_vjp."""
        leaf = positions.detach().requires_grad_(True)
        with torch.enable_grad():
            features = self(leaf)

        def spatial_vjp(grad_features: Tensor, create_graph: bool) -> Tensor:  # [n, out_dim] -> [n, 3]
            return torch.autograd.grad(features, leaf, grad_features, create_graph=create_graph)[0]

        return features, spatial_vjp


# Primes of instant-ngp's spatial hash: decorrelate the three axes.
_HASH_PRIMES = (1, 2654435761, 805459861)


class _Lookup(NamedTuple):
    """One lookup of n points on L levels, corner-major: long contiguous inner loops over the
    points, and the points of one level side by side keep the gathers inside that level's part
    of the table (which fits in cache)."""

    indices: Tensor  # [8, L, n] int64 table rows, corner c = 4 dx + 2 dy + dz
    axis_weights: Tensor  # [3, 2, L, n] linear weights (1 - t, t) along x, y, z
    slopes: Tensor  # [3, L, n] d(cell coordinate) / d(position); 0 where the position was clamped
    weights: Tensor  # trilinear weights, as packed features: [8, L, n] complex, or [8, L, n, 1]
    corner_values: Tensor  # packed [8, L, n] table entries at the corners


def _packed(features: Tensor) -> Tensor:  # [..., f] -> [...] complex when f == 2, else [..., f]
    """Two features as one complex number: gathers, scatters and products of single 8-byte
    elements run several times faster than over a trailing dimension of 2, with the same
    numbers (weights are complex with a zero imaginary part: (a + bi) w = aw + bwi exactly)."""
    if features.shape[-1] == 2 and features.dtype in (torch.float32, torch.float64):
        return torch.view_as_complex(features.contiguous())
    return features


def _unpacked(packed: Tensor) -> Tensor:  # inverse of _packed: [..., f]
    return torch.view_as_real(packed) if packed.is_complex() else packed


def _like_packed(weights: Tensor, packed: Tensor) -> Tensor:  # real [...] -> [...] complex or [..., 1]
    """Real weights in the form that multiplies packed features by plain broadcasting."""
    return weights.to(packed.dtype) if packed.is_complex() else weights[..., None]


def _gather(table: Tensor, indices: Tensor) -> Tensor:  # packed [rows], [8, L, n] -> packed [8, L, n]
    return table.index_select(0, indices.view(-1)).view(*indices.shape, *table.shape[1:])


def _scatter(indices: Tensor, weights: Tensor, grad_features: Tensor, table_shape) -> Tensor:  # -> [rows, f]
    """Sum of weights x grad_features (both packed: [8, L, n], [L, n]) into the table rows.
    index_add_ adds in index order on the CPU (deterministic) and is much faster than
    index_put_'s accumulate."""
    values = weights * grad_features  # packed [8, L, n]
    grad_table = _unpacked(values).new_zeros(table_shape)
    _packed(grad_table).index_add_(0, indices.view(-1), values.view(indices.numel(), *values.shape[3:]))
    return grad_table


def _dot(corner_values: Tensor, grad_features: Tensor) -> Tensor:  # packed [8, L, n], [L, n] -> [8, L, n]
    """Sum over the features of corner_values x grad_features."""
    if corner_values.is_complex():
        return (corner_values * grad_features.conj()).real
    return (corner_values * grad_features).sum(dim=-1)


def _outer3(wx: Tensor, wy: Tensor, wz: Tensor) -> Tensor:  # [2, L, n] x 3 -> [8, L, n], x-major
    return ((wx[:, None] * wy[None, :])[:, :, None] * wz[None, None, :]).flatten(0, 2)


def _interpolate(corner_values: Tensor, weights: Tensor) -> Tensor:  # packed [8, L, n] x 2 -> packed [L, n]
    return (corner_values * weights).sum(dim=0)


def _spatial_gradient(corner_grads: Tensor, lookup: _Lookup) -> Tensor:  # [8, L, n] -> [n, 3]
    """Sum over levels and corners of corner_grads x d(trilinear weight) / d(position)."""
    grads = corner_grads.view(2, 2, 2, *corner_grads.shape[1:])
    wx, wy, wz = lookup.axis_weights
    along_x = ((grads[1] - grads[0]) * (wy[:, None] * wz[None, :])).sum(dim=(0, 1))  # [L, n]
    along_y = ((grads[:, 1] - grads[:, 0]) * (wx[:, None] * wz[None, :])).sum(dim=(0, 1))
    along_z = ((grads[:, :, 1] - grads[:, :, 0]) * (wx[:, None] * wy[None, :])).sum(dim=(0, 1))
    return (torch.stack([along_x, along_y, along_z]) * lookup.slopes).sum(dim=1).t()


def _weight_gradient_along(grad_positions: Tensor, lookup: _Lookup) -> Tensor:  # [n, 3] -> packed weights
    """Sum over axes of grad_positions x d(trilinear weight of each corner) / d(position)."""
    scaled = grad_positions.t().contiguous()[:, None, :] * lookup.slopes  # [3, L, n]
    wx, wy, wz = lookup.axis_weights
    signs = scaled.new_tensor([-1.0, 1.0])[:, None, None]
    sx, sy, sz = (scaled[axis] * signs for axis in range(3))  # [2, L, n]
    along = _outer3(sx, wy, wz) + _outer3(wx, sy, wz) + _outer3(wx, wy, sz)  # [8, L, n]
    return _like_packed(along, lookup.corner_values)


class _HashGridLookup(torch.autograd.Function):
    """Trilinear interpolation of a lookup: (table [rows, f], positions [n, 3]) -> [L, n, f]."""

    @staticmethod
    def forward(ctx, table: Tensor, positions: Tensor, lookup: _Lookup) -> Tensor:
        ctx.lookup = lookup
        ctx.save_for_backward(table)
        return _unpacked(_interpolate(lookup.corner_values, lookup.weights))

    @staticmethod
    def backward(ctx, grad_features: Tensor):
        (table,) = ctx.saved_tensors
        grad_table, grad_positions = _HashGridBackward.apply(grad_features, table, ctx.lookup, ctx.needs_input_grad[:2])
        return grad_table, grad_positions, None


class _HashGridBackward(torch.autograd.Function):
    """The lookup's gradients (grad_features [L, n, f] -> table [rows, f], positions [n, 3]),
    themselves differentiable in grad_features and the table: the eikonal term differentiates
    the spatial gradient. Not in the positions: nothing trains through sample positions, and
    the second derivative of the trilinear weights would cost as much as all the rest."""

    @staticmethod
    def forward(ctx, grad_features: Tensor, table: Tensor, lookup: _Lookup, needs: Tuple[bool, bool]):
        ctx.set_materialize_grads(False)
        grad_features = _packed(grad_features)  # [L, n]
        ctx.lookup, ctx.table_shape = lookup, table.shape
        ctx.save_for_backward(grad_features)
        grad_table = _scatter(lookup.indices, lookup.weights, grad_features, table.shape) if needs[0] else None
        grad_positions = _spatial_gradient(_dot(lookup.corner_values, grad_features), lookup) if needs[1] else None
        return grad_table, grad_positions

    @staticmethod
    def backward(ctx, grad_grad_table, grad_grad_positions):
        (grad_features,) = ctx.saved_tensors
        lookup = ctx.lookup
        grad_of_grad_features = grad_of_table = None
        if grad_grad_positions is not None:
            along = _weight_gradient_along(grad_grad_positions, lookup)  # [8, L, n]
            grad_of_grad_features = _interpolate(lookup.corner_values, along)
            grad_of_table = _scatter(lookup.indices, along, grad_features, ctx.table_shape)
        if grad_grad_table is not None:
            through_table = _interpolate(_gather(_packed(grad_grad_table), lookup.indices), lookup.weights)
            grad_of_grad_features = through_table if grad_of_grad_features is None else grad_of_grad_features + through_table
        if grad_of_grad_features is not None:
            grad_of_grad_features = _unpacked(grad_of_grad_features)
        return grad_of_grad_features, grad_of_table, None, None


class HashEncoding(nn.Module):
    """Multiresolution hash grid (instant-ngp), trilinear, in pure torch so it runs anywhere.

    Input positions are expected in [-bound, bound]^3. Coarse levels whose grid fits in the
    table are indexed densely (no collisions); finer levels are hashed. The gradients are
    written by hand: autograd's gather backward is a serial index_put_ on the CPU and its
    double backward goes through every broadcast of the trilinear weights.
    """

    def __init__(
        self,
        num_levels: int = 16,
        features_per_level: int = 2,
        log2_hashmap_size: int = 19,
        base_resolution: int = 16,
        max_resolution: int = 2048,
        bound: float = 1.0,
        init_scale: float = 1e-4,
    ):
        super().__init__()
        self.num_levels = num_levels
        self.features_per_level = features_per_level
        self.bound = bound
        growth = math.exp((math.log(max_resolution) - math.log(base_resolution)) / max(num_levels - 1, 1))
        self.resolutions = [int(math.floor(base_resolution * growth**level)) for level in range(num_levels)]
        table_size = 2**log2_hashmap_size
        level_sizes = [min(table_size, (resolution + 1) ** 3) for resolution in self.resolutions]
        offsets = torch.tensor([0] + level_sizes).cumsum(0)
        self.table = nn.Parameter(torch.empty(int(offsets[-1]), features_per_level).uniform_(-init_scale, init_scale))
        # Resolutions never shrink, so the densely indexed levels come first.
        self.num_dense_levels = sum((resolution + 1) ** 3 <= table_size for resolution in self.resolutions)
        self.hash_mask = table_size - 1
        self.register_buffer("level_resolution", torch.tensor(self.resolutions, dtype=torch.float32)[:, None], persistent=False)  # [L, 1]
        sides = torch.tensor(self.resolutions[: self.num_dense_levels], dtype=torch.int64) + 1
        strides = torch.stack([sides * sides, sides, torch.ones_like(sides)])  # [3, dense levels]
        primes = torch.tensor(_HASH_PRIMES)[:, None].expand(3, num_levels - self.num_dense_levels)
        self.register_buffer("axis_multipliers", torch.cat([strides, primes], dim=1)[:, None, :, None], persistent=False)  # [3, 1, L, 1]
        self.register_buffer("level_offset", offsets[:-1, None].clone(), persistent=False)  # [L, 1]

    @property
    def out_dim(self) -> int:
        return self.num_levels * self.features_per_level

    def _corner_indices(self, cells: Tensor) -> Tensor:  # [3, L, n] int64 lower corners -> [8, L, n]
        """Table rows of the 8 corners: x side^2 + y side + z on dense levels, instant-ngp's
        (x p0 ^ y p1 ^ z p2) mod table size on hashed ones. The table size is a power of 2, so
        the modulo is a mask, applied per axis before the axes are combined."""
        per_axis = (cells[:, None] + torch.arange(2, device=cells.device)[:, None, None]) * self.axis_multipliers  # [3, 2, L, n]
        dense = self.num_dense_levels
        per_axis[:, :, dense:] &= self.hash_mask
        x, y, z = per_axis[0][:, None, None], per_axis[1][None, :, None], per_axis[2][None, None, :]
        indices = cells.new_empty((2, 2, 2) + cells.shape[1:])  # [2, 2, 2, L, n]
        torch.add(x[..., :dense, :] + y[..., :dense, :], z[..., :dense, :], out=indices[..., :dense, :])
        torch.bitwise_xor(x[..., dense:, :] ^ y[..., dense:, :], z[..., dense:, :], out=indices[..., dense:, :])
        return indices.add_(self.level_offset).flatten(0, 2)  # [8, L, n]

    @torch.no_grad()
    def _lookup(self, positions: Tensor) -> _Lookup:  # [n, 3]
        shifted = (positions.t().contiguous() + self.bound) / (2 * self.bound)  # [3, n], the grid spans [0, 1]
        scaled = shifted.clamp(0.0, 1.0)[:, None, :] * self.level_resolution  # [3, L, n]
        cells = torch.minimum(torch.floor(scaled), self.level_resolution - 1)
        fraction = scaled - cells
        axis_weights = torch.stack([1.0 - fraction, fraction], dim=1)  # [3, 2, L, n]
        inside = ((shifted >= 0.0) & (shifted <= 1.0)).to(positions.dtype) / (2 * self.bound)  # [3, n]
        indices = self._corner_indices(cells.long())
        slopes = self.level_resolution * inside[:, None, :]
        corner_values = _gather(_packed(self.table), indices)
        weights = _like_packed(_outer3(*axis_weights), corner_values)
        return _Lookup(indices, axis_weights, slopes, weights, corner_values)

    def _features(self, positions: Tensor, lookup: _Lookup) -> Tensor:  # -> [n, num_levels * features]
        # float32 even under autocast: the SDF and its gradient need the precision.
        with torch.autocast(positions.device.type, enabled=False):
            features = _HashGridLookup.apply(self.table, positions, lookup)  # [L, n, f]
        return features.permute(1, 0, 2).reshape(positions.shape[0], -1)

    def forward(self, positions: Tensor) -> Tensor:  # [n, 3] -> [n, num_levels * features]
        return self._features(positions, self._lookup(positions))

    def encode_with_spatial_vjp(self, positions: Tensor) -> Tuple[Tensor, SpatialVJP]:
        """Features [n, num_levels * features], differentiable in the table only, and their
        spatial vector-Jacobian product (grad_features -> grad_features . d features / d x,
        [n, 3]), differentiable in grad_features and the table. An SDF's gradient through it
        skips the table gradient that autograd would compute and then drop."""
        lookup = self._lookup(positions)
        features = self._features(positions.detach(), lookup)

        def spatial_vjp(grad_features: Tensor, create_graph: bool) -> Tensor:  # [n, L * f] -> [n, 3]
            per_level = grad_features.view(positions.shape[0], self.num_levels, -1).permute(1, 0, 2)  # [L, n, f]
            with torch.set_grad_enabled(create_graph), torch.autocast(positions.device.type, enabled=False):
                return _HashGridBackward.apply(per_level, self.table, lookup, (False, True))[1]

        return features, spatial_vjp
