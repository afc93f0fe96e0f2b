"""Frequency and hash-grid encodings."""

import torch

from cpast_studio.field_components.encodings import FrequencyEncoding, HashEncoding


def test_frequency_encoding_values_and_size():
    encoding = FrequencyEncoding(3, num_frequencies=2, include_input=True)
    x = torch.tensor([[0.5, -0.25, 1.0]])
    out = encoding(x)
    assert out.shape == (1, encoding.out_dim) == (1, 15)
    assert torch.allclose(out[0, :3], x[0])
    assert torch.allclose(out[0, 3:9], torch.sin(torch.tensor([0.5, 1.0, -0.25, -0.5, 1.0, 2.0])))


def test_hash_grid_is_trilinear_within_a_cell_and_has_exact_gradients():
    torch.manual_seed(0)
    grid = HashEncoding(num_levels=3, features_per_level=2, log2_hashmap_size=10, base_resolution=4, max_resolution=32)
    with torch.no_grad():
        grid.table.normal_()
    assert grid.out_dim == 6
    positions = (torch.rand(64, 3) * 1.8 - 0.9).double()
    grid = grid.double()
    assert torch.autograd.gradcheck(grid, (positions.requires_grad_(),), eps=1e-6, atol=1e-4)
    # Trilinear: halfway between two grid vertices of the coarsest level is their mean.
    cell = 2.0 / grid.resolutions[0]
    a = torch.tensor([[-1.0 + cell, -1.0 + cell, -1.0 + cell]], dtype=torch.float64)
    b = a + torch.tensor([[cell, 0.0, 0.0]], dtype=torch.float64)
    mid = (a + b) / 2
    level0 = slice(0, 2)
    assert torch.allclose(grid(mid)[:, level0], (grid(a)[:, level0] + grid(b)[:, level0]) / 2)


def test_hash_grid_dense_levels_have_no_collisions():
    grid = HashEncoding(num_levels=2, log2_hashmap_size=12, base_resolution=8, max_resolution=64)
    assert grid.level_is_dense.tolist() == [True, False]
    cells = torch.stack(torch.meshgrid(*[torch.arange(9)] * 3, indexing="ij"), -1).reshape(-1, 1, 1, 3)
    indices = grid._table_indices(cells.expand(-1, 2, 1, 3))[:, 0, 0]
    assert indices.unique().numel() == 9**3
