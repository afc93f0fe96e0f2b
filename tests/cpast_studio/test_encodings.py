"""Frequency and hash-grid encodings: the hash grid's hand-written gradients against autograd
through a plain reference implementation."""

import itertools

import pytest
import torch

from cpast_studio.field_components.encodings import FrequencyEncoding, HashEncoding

PRIMES = (1, 2654435761, 805459861)  # instant-ngp's


def reference_hash_encoding(grid: HashEncoding, positions):  # [n, 3] -> [n, L * f], plain autograd
    """instant-ngp's grid written the obvious way, one level and one corner at a time."""
    table_size = grid.hash_mask + 1
    unit = ((positions + grid.bound) / (2 * grid.bound)).clamp(0.0, 1.0)
    offset, levels = 0, []
    for resolution in grid.resolutions:
        scaled = unit * resolution
        cell = torch.minimum(torch.floor(scaled), torch.tensor(resolution - 1.0, dtype=scaled.dtype))
        fraction = scaled - cell
        dense = (resolution + 1) ** 3 <= table_size
        features = 0.0
        for corner in itertools.product((0, 1), repeat=3):
            x, y, z = (cell.long() + torch.tensor(corner)).unbind(-1)
            if dense:
                index = (x * (resolution + 1) + y) * (resolution + 1) + z
            else:
                index = ((x * PRIMES[0]) ^ (y * PRIMES[1]) ^ (z * PRIMES[2])) % table_size
            weight = 1.0
            for axis, side in enumerate(corner):
                weight = weight * (fraction[:, axis] if side else 1.0 - fraction[:, axis])
            features = features + weight[:, None] * grid.table[offset + index]
        levels.append(features)
        offset += min(table_size, (resolution + 1) ** 3)
    return torch.cat(levels, dim=-1)


def random_grid(dtype=torch.float64, **options):
    torch.manual_seed(0)
    grid = HashEncoding(**{"num_levels": 4, "log2_hashmap_size": 10, "base_resolution": 4, "max_resolution": 64, **options})
    with torch.no_grad():
        grid.table.normal_()
    return grid.to(dtype)


def eikonal_gradients(encode, grid, positions, mlp):
    """d(mlp(encode(x)))/dx, and the table's and the MLP's gradients of an eikonal-like loss
    on it: a double backward through the encoding."""
    positions = positions.clone().requires_grad_(True)
    sdf = mlp(encode(positions)).sum()
    (spatial,) = torch.autograd.grad(sdf, positions, create_graph=True)
    loss = ((spatial.norm(dim=-1) - 1.0) ** 2).mean() + encode(positions).square().mean()
    table_gradient, *mlp_gradients = torch.autograd.grad(loss, [grid.table, *mlp.parameters()], materialize_grads=True)
    return spatial.detach(), table_gradient, mlp_gradients


def test_frequency_encoding_values_and_size():
    encoding = FrequencyEncoding(3, num_frequencies=2, include_input=True)
    x = torch.tensor([[0.5, -0.25, 1.0]])
    out = encoding(x)
    assert out.shape == (1, encoding.out_dim) == (1, 15)
    assert torch.allclose(out[0, :3], x[0])
    assert torch.allclose(out[0, 3:9], torch.sin(torch.tensor([0.5, 1.0, -0.25, -0.5, 1.0, 2.0])))


@pytest.mark.parametrize(
    "features_per_level, log2_hashmap_size, dense_levels",
    [(2, 10, 1), (1, 10, 1), (4, 10, 1), (2, 6, 0), (2, 16, 3)],  # 2 features: the packed (complex) path
)
def test_hash_grid_matches_the_reference_values_and_first_derivatives(features_per_level, log2_hashmap_size, dense_levels):
    grid = random_grid(features_per_level=features_per_level, log2_hashmap_size=log2_hashmap_size)
    assert grid.resolutions == [4, 10, 25, 63] and grid.num_dense_levels == dense_levels  # (r + 1)^3 entries fit
    positions = torch.rand(300, 3, dtype=torch.float64) * 2.4 - 1.2  # some outside the grid: clamped
    assert torch.equal(grid(positions), reference_hash_encoding(grid, positions))
    weights = torch.randn(grid.out_dim, dtype=torch.float64)
    grads = [torch.autograd.grad((encode(p) @ weights).sum(), [grid.table, p]) for encode, p in
             ((grid, positions.clone().requires_grad_(True)), (lambda x: reference_hash_encoding(grid, x), positions.clone().requires_grad_(True)))]
    assert torch.allclose(grads[0][0], grads[1][0], rtol=1e-12, atol=1e-12)  # table
    assert torch.allclose(grads[0][1], grads[1][1], rtol=1e-10, atol=1e-10)  # positions
    inside = torch.rand(20, 3, dtype=torch.float64) * 1.8 - 0.9
    assert torch.autograd.gradcheck(grid, (inside.requires_grad_(True),), eps=1e-6, atol=1e-5, fast_mode=True)


def test_hash_grid_eikonal_double_backward_matches_the_reference():
    grid = random_grid()
    positions = torch.rand(200, 3, dtype=torch.float64) * 1.8 - 0.9
    mlp = torch.nn.Sequential(torch.nn.Linear(grid.out_dim, 16), torch.nn.Softplus(beta=10), torch.nn.Linear(16, 1)).double()
    spatial, table_gradient, mlp_gradients = eikonal_gradients(grid, grid, positions, mlp)
    expected = eikonal_gradients(lambda x: reference_hash_encoding(grid, x), grid, positions, mlp)
    assert torch.allclose(spatial, expected[0], rtol=1e-10, atol=1e-10)
    assert torch.allclose(table_gradient, expected[1], rtol=1e-9, atol=1e-12)
    assert all(torch.allclose(got, want, rtol=1e-9, atol=1e-12) for got, want in zip(mlp_gradients, expected[2]))
    assert table_gradient.abs().sum() > 0


def test_hash_grid_float32_matches_the_reference():
    grid = random_grid(dtype=torch.float32, num_levels=8, log2_hashmap_size=14, max_resolution=512)
    positions = torch.rand(600, 3) * 1.8 - 0.9
    mlp = torch.nn.Sequential(torch.nn.Linear(grid.out_dim, 16), torch.nn.Softplus(beta=10), torch.nn.Linear(16, 1))
    assert torch.allclose(grid(positions), reference_hash_encoding(grid, positions), rtol=0.0, atol=1e-6)
    spatial, table_gradient, _ = eikonal_gradients(grid, grid, positions, mlp)
    expected_spatial, expected_table_gradient, _ = eikonal_gradients(lambda x: reference_hash_encoding(grid, x), grid, positions, mlp)
    assert spatial.dtype == table_gradient.dtype == torch.float32
    assert torch.allclose(spatial, expected_spatial, rtol=1e-4, atol=1e-4)
    assert torch.allclose(table_gradient, expected_table_gradient, rtol=1e-3, atol=1e-6)


@pytest.mark.parametrize("encoding", [random_grid(dtype=torch.float32), FrequencyEncoding(3, 4, include_input=False)])
def test_encode_with_spatial_vjp_matches_autograd(encoding):
    positions = torch.rand(500, 3) * 1.8 - 0.9
    grad_features = torch.randn(500, encoding.out_dim)
    leaf = positions.clone().requires_grad_(True)
    (expected,) = torch.autograd.grad(encoding(leaf), leaf, grad_features)
    features, spatial_vjp = encoding.encode_with_spatial_vjp(positions)
    assert torch.allclose(features, encoding(positions))
    assert torch.allclose(spatial_vjp(grad_features, False), expected, rtol=1e-5, atol=1e-5)


def test_hash_grid_backward_is_deterministic_with_threads():
    torch.set_num_threads(2)
    grid = random_grid(dtype=torch.float32, num_levels=6, log2_hashmap_size=12, max_resolution=256)
    positions = torch.rand(8000, 3) * 1.8 - 0.9
    mlp = torch.nn.Sequential(torch.nn.Linear(grid.out_dim, 16), torch.nn.Softplus(beta=10), torch.nn.Linear(16, 1))
    first = eikonal_gradients(grid, grid, positions, mlp)[1]
    second = eikonal_gradients(grid, grid, positions, mlp)[1]
    assert torch.equal(first, second)


def test_hash_grid_dense_levels_have_no_collisions():
    grid = HashEncoding(num_levels=2, log2_hashmap_size=12, base_resolution=8, max_resolution=64)
    assert grid.num_dense_levels == 1
    cells = torch.stack(torch.meshgrid(*[torch.arange(8)] * 3, indexing="ij")).reshape(3, 1, -1).expand(3, 2, -1)
    indices = grid._corner_indices(cells)[:, 0]  # [8 corners, 8^3 lower corners] on level 0
    assert indices.unique().numel() == 9**3  # every vertex of the 8^3 cells, each its own row
    assert indices.min() == 0 and indices.max() == 9**3 - 1
