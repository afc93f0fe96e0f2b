"""NeuS weights, sampling and the SDF field's geometric initialisation."""

import torch

from cpast_method.fields.sdf_field import SDFField
from cpast_method.fields.sdf_field_config import SDFFieldConfig
from cpast_method.model_components.neus_rendering import neus_alphas, weights_from_alphas
from cpast_method.model_components.neus_sampler import NeuSSampler

SPHERE_RADIUS = 0.5


def sphere_sdf(positions):  # [n, 3] -> [n, 1]
    return positions.norm(dim=-1, keepdim=True) - SPHERE_RADIUS


def test_neus_weights_peak_at_the_surface_of_an_analytic_sdf():
    torch.manual_seed(0)
    num_rays, num_samples = 16, 256
    origins = torch.nn.functional.normalize(torch.randn(num_rays, 3), dim=-1) * 2.0
    directions = torch.nn.functional.normalize(-origins + 0.1 * torch.randn(num_rays, 3), dim=-1)
    z_vals = torch.linspace(0.5, 3.5, num_samples).expand(num_rays, -1)
    deltas = torch.full((num_rays, num_samples, 1), 3.0 / num_samples)
    mids = z_vals[..., None] + deltas / 2
    positions = origins[:, None] + directions[:, None] * mids
    sdf = sphere_sdf(positions.reshape(-1, 3)).reshape(num_rays, num_samples, 1)
    gradients = torch.nn.functional.normalize(positions, dim=-1)
    alphas = neus_alphas(sdf, gradients, directions[:, None].expand_as(positions), deltas, torch.tensor(200.0))
    weights = weights_from_alphas(alphas)[..., 0]
    # Analytic first hit of each ray with the sphere.
    b = (origins * directions).sum(-1)
    c = (origins * origins).sum(-1) - SPHERE_RADIUS**2
    first_hit = -b - torch.sqrt(b * b - c)
    peak = mids[..., 0].gather(1, weights.argmax(dim=1, keepdim=True))[:, 0]
    assert torch.all((peak - first_hit).abs() < 2 * 3.0 / num_samples)
    assert torch.all(weights.sum(dim=1) > 0.95)  # opaque surface: all the weight on the first hit


def test_upsampling_concentrates_samples_near_the_surface():
    torch.manual_seed(0)
    origins = torch.tensor([[0.0, 0.0, -2.0]]).repeat(8, 1)
    directions = torch.tensor([[0.0, 0.0, 1.0]]).repeat(8, 1)
    nears, fars = torch.full((8, 1), 1.0), torch.full((8, 1), 3.0)
    sampler = NeuSSampler(num_samples=32, num_importance=32, num_upsample_steps=4)
    z_vals = sampler.upsample(origins, directions, sampler.uniform_distances(nears, fars, perturb=False), sphere_sdf)
    assert z_vals.shape == (8, 64)
    assert torch.all(z_vals[:, 1:] >= z_vals[:, :-1])
    near_surface = ((z_vals - 1.5).abs() < 0.1).sum(dim=1)
    assert torch.all(near_surface >= 24)  # uniform sampling alone would put ~3 there


def _zero_crossing_radii(field, num_directions=64):
    directions = torch.nn.functional.normalize(torch.randn(num_directions, 3), dim=-1)
    radii = torch.linspace(0.01, 1.0, 400)
    positions = directions[:, None, :] * radii[None, :, None]
    with torch.no_grad():
        sdf = field.sdf(positions.reshape(-1, 3)).reshape(num_directions, -1)
    first_positive = (sdf > 0).float().argmax(dim=1)
    return radii[first_positive], sdf


def test_geometric_init_gives_a_sphere_for_both_encodings():
    torch.manual_seed(0)
    configs = [
        SDFFieldConfig(num_layers=8, hidden_dim=256),
        SDFFieldConfig(encoding="hash", num_layers=2, hidden_dim=64, skip_layers=(), geometric_feature_dim=15, hash_log2_size=14),
    ]
    for config in configs:
        field = SDFField(config, num_images=3)
        radii, sdf = _zero_crossing_radii(field)
        assert torch.all(sdf[:, 0] < 0), "the center starts inside"
        assert torch.all(sdf[:, -1] > 0), "the unit sphere starts outside"
        assert abs(radii.mean().item() - config.init_radius) < 0.1
        assert radii.std().item() < 0.08


def test_sdf_gradient_is_close_to_unit_length_at_init():
    """On the initial sphere the SDF's gradient is a unit outward normal, as an exact SDF's: the
    paper-sized frequency MLP (4 x 128 here) within 0.4 of unit length and 0.15 in the median,
    the CPU methods' hash grid within 0.05 (measured: 0.64 to 1.04, median 0.87; 0.985 to 1.008)."""
    configs = [
        (SDFFieldConfig(num_layers=4, hidden_dim=128), 0.4),
        (SDFFieldConfig(encoding="hash", num_layers=2, hidden_dim=64, skip_layers=(), geometric_feature_dim=15, hash_log2_size=14), 0.05),
    ]
    for config, tolerance in configs:
        torch.manual_seed(0)
        field = SDFField(config, num_images=1)
        positions = torch.nn.functional.normalize(torch.randn(256, 3), dim=-1) * config.init_radius
        _, _, gradients = field.sdf_features_gradients(positions, create_graph=False)
        cosine = (torch.nn.functional.normalize(gradients, dim=-1) * torch.nn.functional.normalize(positions, dim=-1)).sum(-1)
        assert cosine.mean() > 0.9 and cosine.min() > 0.8  # normals point outwards
        lengths = gradients.norm(dim=-1)
        assert (lengths - 1).abs().max() < tolerance, (config.encoding, lengths.min(), lengths.max())
        assert (lengths.median() - 1).abs() < min(tolerance, 0.15), (config.encoding, lengths.median())
