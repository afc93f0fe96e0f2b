"""The SDF field's gradient modes: the analytic one (autograd through the MLP + the encoding's
own spatial derivative) against plain autograd through the positions; finite differences."""

import pytest
import torch

from cpast_method.fields.sdf_field import SDFField
from cpast_method.fields.sdf_field_config import SDFFieldConfig

SMALL = dict(num_layers=3, hidden_dim=48, skip_layers=(1,), geometric_feature_dim=7, num_layers_color=2, hidden_dim_color=16, appearance_embedding_dim=4)
HASH = dict(encoding="hash", hash_num_levels=6, hash_log2_size=12, hash_max_resolution=128)


def small_field(**options) -> SDFField:
    torch.manual_seed(0)
    field = SDFField(SDFFieldConfig(**{**SMALL, **options}), num_images=3)
    with torch.no_grad():  # away from the geometric init, where the encoding's input weights are zero
        for parameter in field.sdf_network.parameters():
            parameter.add_(torch.randn_like(parameter) * 0.05)
    return field


def autograd_through_positions(field, positions):  # the plain way: dSDF/dx by autograd, create_graph
    positions = positions.clone().requires_grad_(True)
    sdf, features = field.sdf_network(positions)
    (gradients,) = torch.autograd.grad(sdf, positions, torch.ones_like(sdf), create_graph=True)
    return sdf, features, gradients


def training_gradients(field, sdf, features, gradients):
    """Parameter gradients of a loss on the SDF, the features and an eikonal term."""
    loss = sdf.abs().mean() + features.square().mean() + ((gradients.norm(dim=-1) - 1.0) ** 2).mean()
    return torch.autograd.grad(loss, list(field.sdf_network.parameters()), materialize_grads=True)


@pytest.mark.parametrize("encoding", [HASH, dict(encoding="frequency")])
def test_analytic_gradient_and_its_double_backward_match_autograd(encoding):
    field = small_field(**encoding)
    positions = torch.rand(400, 3) * 1.6 - 0.8
    sdf, features, gradients = field.sdf_features_gradients(positions, create_graph=True)
    expected = autograd_through_positions(field, positions)
    assert torch.allclose(sdf, expected[0]) and torch.allclose(features, expected[1])
    assert torch.allclose(gradients, expected[2], rtol=1e-4, atol=1e-5)
    assert (gradients - gradients.mean(dim=0)).abs().max() > 0.1  # the field is not a plain sphere
    got = training_gradients(field, sdf, features, gradients)
    want = training_gradients(field, *expected)
    assert all(torch.allclose(g, w, rtol=1e-3, atol=1e-6) for g, w in zip(got, want))
    assert all(g.abs().sum() > 0 for g in got)


def test_gradient_without_graph_is_detached():
    field = small_field(**HASH)
    _, _, gradients = field.sdf_features_gradients(torch.rand(50, 3) - 0.5, create_graph=False)
    assert not gradients.requires_grad


def test_finite_difference_gradient_approximates_the_analytic_one_and_trains():
    field = small_field(**HASH, gradient_mode="finite_difference", finite_difference_step=1e-3)
    positions = torch.rand(300, 3) * 1.6 - 0.8
    sdf, features, gradients = field.sdf_features_gradients(positions, create_graph=True)
    analytic = autograd_through_positions(field, positions)
    # the same values (up to float rounding: the finite-difference path runs 7x the rows through the MLP at once)
    torch.testing.assert_close(sdf, analytic[0], rtol=0, atol=1e-6)
    torch.testing.assert_close(features, analytic[1], rtol=0, atol=1e-6)
    # central differences over a step of 1/8 of the finest cell: close, not equal (trilinear kinks)
    assert torch.nn.functional.cosine_similarity(gradients, analytic[2], dim=-1).median().item() > 0.99
    assert (gradients.norm(dim=-1) / analytic[2].norm(dim=-1)).median().item() == pytest.approx(1.0, abs=0.02)
    parameter_gradients = training_gradients(field, sdf, features, gradients)
    assert field.sdf_network.encoding.table in list(field.sdf_network.parameters())
    assert all(torch.isfinite(g).all() for g in parameter_gradients)
    assert parameter_gradients[0].abs().sum() > 0  # the eikonal term reaches the table, to first order


@pytest.mark.parametrize("encoding", [HASH, dict(encoding="frequency")])
def test_sdf_and_its_gradient_stay_float32_under_mixed_precision(encoding):
    field = small_field(**encoding)
    positions = torch.rand(200, 3) * 1.6 - 0.8
    exact = field.sdf_features_gradients(positions, create_graph=False)
    with torch.autocast("cpu", dtype=torch.bfloat16):  # what --mixed-precision does on a GPU, here on the CPU
        mixed = field.sdf_features_gradients(positions, create_graph=True)
        hidden = field.color_network.mlp[0](torch.zeros(1, field.color_network.mlp[0].in_features))
    assert hidden.dtype == torch.bfloat16  # autocast is on: the color MLP runs in half precision
    for full, under_autocast in zip(exact, mixed):
        assert under_autocast.dtype == torch.float32
        assert torch.allclose(full, under_autocast, atol=1e-6)
