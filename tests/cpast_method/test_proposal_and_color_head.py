"""Proposal sampling (neus-facto) and the luminance-chroma color head."""

import numpy as np
import torch

from cpast_method.fields.color_heads import LuminanceChromaHead
from cpast_method.fields.sdf_field import ColorNetwork
from cpast_method.fields.sdf_field_config import SDFFieldConfig
from cpast_method.losses.color_loss import color_appearance_loss, luminance
from cpast_method.model_components.proposal_sampler import ProposalSampler, interlevel_loss
from cpast_studio.evaluation.mesh_metrics import chromaticity


def test_interlevel_loss_is_zero_when_the_proposal_covers_the_final_weights():
    edges = torch.linspace(0, 1, 9).expand(2, -1)
    weights = torch.tensor([[0, 0, 0.1, 0.8, 0.1, 0, 0, 0]] * 2)
    assert interlevel_loss(edges, weights, [(edges, weights)]).item() < 1e-6
    coarse_edges = torch.linspace(0, 1, 5).expand(2, -1)
    coarse = torch.tensor([[0, 0.9, 0.1, 0]] * 2)  # covers intervals 2-5 (of 8), the surface included
    assert interlevel_loss(edges, weights, [(coarse_edges, coarse)]).item() < 1e-6
    missing = torch.tensor([[0.9, 0.1, 0, 0]] * 2)  # puts the mass in front of the surface
    assert interlevel_loss(edges, weights, [(coarse_edges, missing)]).item() > 0.05  # (0.7^2 / 0.8 + 0.1) / 8


def test_proposal_sampler_returns_sorted_edges_inside_near_far():
    torch.manual_seed(0)
    sampler = ProposalSampler((16, 8), num_samples=6)
    origins = torch.zeros(5, 3)
    directions = torch.nn.functional.normalize(torch.randn(5, 3), dim=-1)
    nears, fars = torch.full((5, 1), 0.2), torch.full((5, 1), 1.0)
    edges, levels = sampler(origins, directions, nears, fars, perturb=True)
    assert edges.shape == (5, 7) and [lvl[1].shape for lvl in levels] == [(5, 16), (5, 8)]
    assert torch.all(edges[:, 1:] >= edges[:, :-1])
    assert torch.allclose(edges[:, 0], nears[:, 0]) and torch.allclose(edges[:, -1], fars[:, 0])
    interlevel_loss(edges, torch.rand(5, 6), levels).backward()  # trains the proposal fields
    assert all(p.grad is not None for p in sampler.fields[0].mlp.parameters())


def test_luminance_chroma_head_is_gray_at_zero_chroma_and_keeps_luminance():
    head = LuminanceChromaHead()
    raw = torch.tensor([[0.3, 0.0, 0.0], [-0.5, 0.2, -0.1]])
    rgb = head(raw)
    assert torch.allclose(rgb[0], torch.sigmoid(torch.tensor(0.3)).expand(3))  # no chroma: gray
    assert torch.allclose(luminance(rgb), torch.sigmoid(raw[:, 0]), atol=1e-6)


def test_luminance_chroma_head_keeps_hue_and_saturation_at_any_brightness():
    head = LuminanceChromaHead()
    saturated_chroma = torch.tensor([[0.9, -0.2]])  # a saturated magenta-red
    dark, bright = (head(torch.cat([torch.tensor([[y]]), saturated_chroma], dim=-1)) for y in (-1.5, 0.0))
    assert luminance(bright) > 2.5 * luminance(dark)
    assert (bright < 1).all() and (dark > 0).all()  # nothing clamped
    # chromaticity as ns-eval-mesh scores it
    dark_chroma, bright_chroma = chromaticity(dark.double().numpy()), chromaticity(bright.double().numpy())
    assert np.allclose(dark_chroma, bright_chroma, atol=1e-6)
    assert bright_chroma[0, 0] > 0.45  # saturated, not pale (gray: 1/3)


def test_gray_photos_do_not_move_the_chroma_of_the_head():
    raw = torch.tensor([[0.2, 0.1, -0.3]], requires_grad=True)
    gray_target = torch.full((1, 3), 0.8)
    color_appearance_loss(LuminanceChromaHead()(raw), gray_target, torch.tensor([True])).backward()
    assert raw.grad[0, 0] != 0 and torch.allclose(raw.grad[0, 1:], torch.zeros(2), atol=1e-7)


def test_chroma_apart_from_the_appearance_is_the_same_for_every_photo_and_view():
    torch.manual_seed(0)
    config = SDFFieldConfig(color_output="luminance_chroma", chroma_sees_appearance=False, geometric_feature_dim=4,
                            num_layers_color=2, hidden_dim_color=16, appearance_embedding_dim=3)
    network = ColorNetwork(config)
    torch.nn.init.normal_(network.chroma_mlp[-1].weight, std=0.3)  # as after training on color photos
    positions, normals, features = torch.randn(20, 3), torch.randn(20, 3), torch.randn(20, 4)
    views = torch.nn.functional.normalize(torch.randn(2, 20, 3), dim=-1)
    one = network(positions, views[0], normals, features, torch.randn(20, 3))
    other = network(positions, views[1], normals, features, torch.randn(20, 3))  # another photo, from elsewhere
    assert not torch.allclose(luminance(one), luminance(other))  # the appearance still sets the luminance
    chroma = lambda rgb: rgb / luminance(rgb)[:, None] - 1  # noqa: E731  (the head's a u + b v)
    assert chroma(one).abs().max() > 0.01
    unclamped = ((one > 0) & (one < 1) & (other > 0) & (other < 1)).all(dim=-1)
    assert unclamped.sum() >= 10  # clamped channels hide the chroma: compare where none is
    assert torch.allclose(chroma(one)[unclamped], chroma(other)[unclamped], atol=1e-6)
