"""The paper's two losses as standalone modules, and the eikonal term."""

import numpy as np
import pytest
import torch

from cpast_method.fields.color_heads import LuminanceChromaHead
from cpast_method.losses.color_loss import color_appearance_loss, color_loss, luminance, relative_chroma_loss, rgb_loss
from cpast_method.losses.eikonal_loss import eikonal_loss
from cpast_method.losses.geometry_loss import PointCloudSDFLoss
from cpast_studio.data.point_cloud import VisiblePointCloud


def test_luminance_uses_rec709_weights():
    assert luminance(torch.tensor([1.0, 0.0, 0.0])).item() == pytest.approx(0.2126)
    assert luminance(torch.tensor([0.0, 1.0, 0.0])).item() == pytest.approx(0.7152)
    assert luminance(torch.tensor([0.0, 0.0, 1.0])).item() == pytest.approx(0.0722)


def test_color_appearance_loss_lets_gray_photos_see_a_red_surface_as_its_luminance():
    red = torch.tensor([[0.8, 0.1, 0.1]])
    gray_photo_of_red = luminance(red)[:, None].expand(-1, 3)  # what a gray photo records
    is_gray = torch.tensor([True])
    # The luminance loss is satisfied by the red rendering; the old RGB loss forces it to gray.
    assert color_appearance_loss(red, gray_photo_of_red, is_gray).item() == pytest.approx(0.0, abs=1e-12)
    assert rgb_loss(red, gray_photo_of_red, is_gray).item() > 0.1
    # Color photos are compared on all three channels: 1/2 |C - C'|^2.
    target = torch.tensor([[0.7, 0.2, 0.1]])
    expected = 0.5 * ((red - target) ** 2).sum()
    assert color_appearance_loss(red, target, torch.tensor([False])).item() == pytest.approx(expected.item())


def test_color_loss_mode_switch_and_gray_term():
    rendered = torch.tensor([[0.5, 0.5, 0.5], [0.2, 0.4, 0.6]])
    target = torch.tensor([[0.3, 0.3, 0.3], [0.2, 0.4, 0.6]])
    is_gray = torch.tensor([True, False])
    gray_term = 0.5 * (0.3 - 0.5) ** 2
    assert color_loss("luminance", rendered, target, is_gray).item() == pytest.approx(gray_term / 2)
    assert color_loss("rgb", rendered, target, is_gray).item() == pytest.approx(0.5 * 3 * 0.2**2 / 2)


def test_relative_chroma_loss_weighs_a_dark_surfaces_hue_as_a_bright_ones():
    slate_hue, warm_hue = torch.tensor([0.95, 1.0, 1.12]), torch.tensor([1.12, 1.0, 0.8])  # rgb at luminance ~1
    slate_hue, warm_hue = slate_hue / luminance(slate_hue), warm_hue / luminance(warm_hue)
    from_color_photo = torch.tensor([False])  # is_gray
    for brightness in (0.1, 0.8):  # the photo shows slate; the rendering took the warm stone's hue
        target, rendered = (brightness * slate_hue)[None], (brightness * warm_hue)[None]
        expected = ((warm_hue - slate_hue) ** 2).sum().item()
        assert relative_chroma_loss(rendered, target, from_color_photo).item() == pytest.approx(expected, rel=1e-5)
    # the RGB error of the same hue error is 64x smaller on the surface 8x darker
    dark = color_appearance_loss((0.1 * warm_hue)[None], (0.1 * slate_hue)[None], from_color_photo)
    bright = color_appearance_loss((0.8 * warm_hue)[None], (0.8 * slate_hue)[None], from_color_photo)
    assert (bright / dark).item() == pytest.approx(64.0, rel=1e-4)
    # exposure is not hue; gray rays and rays too dark to have a hue add nothing
    assert relative_chroma_loss((0.3 * slate_hue)[None], (0.7 * slate_hue)[None], from_color_photo).item() == pytest.approx(0.0, abs=1e-10)
    assert relative_chroma_loss((0.5 * warm_hue)[None], (0.5 * slate_hue)[None], torch.tensor([True])).item() == 0.0
    assert relative_chroma_loss((0.01 * warm_hue)[None], (0.01 * slate_hue)[None], from_color_photo).item() == 0.0


def test_relative_chroma_loss_trains_the_chroma_of_the_luminance_chroma_head_alone():
    raw = torch.tensor([[0.3, 0.2, -0.1]], requires_grad=True)  # luminance logit, chroma (a, b)
    target = torch.tensor([[0.05, 0.10, 0.06]])  # a dark, greenish pixel
    relative_chroma_loss(LuminanceChromaHead()(raw), target, torch.tensor([False])).backward()
    assert raw.grad[0, 0].item() == pytest.approx(0.0, abs=1e-5) and raw.grad[0, 1:].abs().min() > 1e-3


def test_eikonal_loss_is_zero_for_unit_gradients():
    unit = torch.nn.functional.normalize(torch.randn(100, 3), dim=-1)
    assert eikonal_loss(unit).item() == pytest.approx(0.0, abs=1e-10)
    assert eikonal_loss(2 * unit).item() == pytest.approx(1.0)


def _two_image_cloud():
    """Image 0 sees two points on the sphere of radius 0.5, image 1 two points 0.4 off it."""
    positions = np.array([[0.5, 0, 0], [0, 0.5, 0], [0, 0, 0.9], [0, 0, -0.9]], dtype=np.float32)
    return VisiblePointCloud.from_lists(positions, np.zeros((4, 3), np.uint8), [np.array([0, 1]), np.array([2, 3])])


def sphere_sdf(positions):
    return positions.norm(dim=-1, keepdim=True) - 0.5


def test_geometry_loss_uses_the_points_visible_from_one_image_of_the_batch():
    """Each step, every point comes from one image of the batch, drawn by its share of the rays;
    never from an image with no ray in the batch, never from two images at once."""
    cloud = VisiblePointCloud.from_lists(np.arange(27, dtype=np.float32).reshape(9, 3), np.zeros((9, 3), np.uint8),
                                         [np.arange(3), np.arange(3, 6), np.arange(6, 9)])  # image k sees points 3k..3k+2
    loss = PointCloudSDFLoss(cloud, weight=0.1, num_points=60)
    torch.manual_seed(0)
    batch = torch.tensor([2, 0, 2, 2])  # a quarter of the rays from image 0, none from image 1
    drawn_images = []
    for _ in range(400):
        drawn, sees_points = loss.sample_points(batch)
        images = set((drawn[:, 0] / 9).long().tolist())  # point p is at (3p, 3p + 1, 3p + 2), seen by image p // 3
        assert len(images) == 1 and bool(sees_points.all())
        drawn_images.append(images.pop())
    counts = np.bincount(drawn_images, minlength=3)
    assert counts[1] == 0 and 0.18 < counts[0] / 400 < 0.32
    # The loss of a mixed batch is the loss of one of its images, not a mix: 0 on the sphere, 0.04 off it.
    mixed_loss = PointCloudSDFLoss(_two_image_cloud(), weight=0.1, num_points=10)
    values = {round(mixed_loss(sphere_sdf, torch.tensor([0, 1, 0, 1])).item(), 6) for _ in range(40)}
    assert values == {0.0, 0.04}


def test_geometry_loss_subsamples_and_its_gradient_pulls_the_surface_to_the_points():
    positions = np.random.default_rng(0).normal(size=(500, 3)).astype(np.float32)
    positions = 0.7 * positions / np.linalg.norm(positions, axis=1, keepdims=True)
    cloud = VisiblePointCloud.from_lists(positions, np.zeros((500, 3), np.uint8), [np.arange(500)])
    loss = PointCloudSDFLoss(cloud, weight=0.1, num_points=64)
    assert loss.sample_points(torch.zeros(4, dtype=torch.long))[0].shape == (64, 3)
    radius = torch.tensor(0.5, requires_grad=True)
    value = loss(lambda x: x.norm(dim=-1, keepdim=True) - radius, torch.zeros(4, dtype=torch.long))
    value.backward()
    assert radius.grad.item() < 0  # growing the sphere towards the points lowers the loss


def test_geometry_loss_draws_only_the_chosen_images_points_and_all_of_them():
    cloud = VisiblePointCloud.from_lists(np.arange(30, dtype=np.float32).reshape(10, 3), np.zeros((10, 3), np.uint8), [np.arange(6), np.arange(6, 10), np.array([], np.int64)])
    loss = PointCloudSDFLoss(cloud, num_points=400)
    torch.manual_seed(0)
    for image, expected in ((0, range(6)), (1, range(6, 10))):
        drawn, sees_points = loss.sample_points(torch.full((5,), image))
        assert bool(sees_points.all()) and drawn.shape == (400, 3)
        assert set((drawn[:, 0] / 3).long().tolist()) == set(expected)  # every visible point, nothing else


def test_geometry_loss_from_the_batch_draws_the_points_of_every_image_of_the_batch():
    cloud = VisiblePointCloud.from_lists(np.arange(30, dtype=np.float32).reshape(10, 3), np.zeros((10, 3), np.uint8), [np.arange(6), np.arange(6, 10), np.array([], np.int64)])
    loss = PointCloudSDFLoss(cloud, num_points=400, points_from="batch")
    torch.manual_seed(0)
    drawn, sees_points = loss.sample_points(torch.tensor([0, 1, 1, 2]))
    point_ids = (drawn[:, 0] / 3).long()
    assert set(point_ids[sees_points].tolist()) == set(range(10))  # both images' points
    assert 0.15 < (~sees_points).float().mean().item() < 0.35  # ~1 draw in 4 is from image 2, which sees nothing
    assert set(loss.sample_points(torch.zeros(3, dtype=torch.long))[0][:, 0].div(3).long().tolist()) == set(range(6))


def test_geometry_loss_from_the_batch_averages_over_the_draws_whose_image_sees_points():
    cloud = VisiblePointCloud.from_lists(np.full((2, 3), 0.9 / 3**0.5, np.float32), np.zeros((2, 3), np.uint8), [np.array([0, 1]), np.array([], np.int64)])
    loss = PointCloudSDFLoss(cloud, weight=0.1, num_points=64, points_from="batch")
    assert loss(sphere_sdf, torch.tensor([0, 1, 1, 1])).item() == pytest.approx(0.1 * 0.4)  # |0.9 - 0.5|, image 1's draws left out
    assert loss(sphere_sdf, torch.ones(4, dtype=torch.long)).item() == 0.0


def test_an_image_that_sees_no_points_adds_no_geometry_loss():
    cloud = VisiblePointCloud.from_lists(np.full((2, 3), 0.9, np.float32), np.zeros((2, 3), np.uint8), [np.array([0, 1]), np.array([], np.int64)])
    for learnable in (False, True):
        loss = PointCloudSDFLoss(cloud, learnable_weight=learnable)
        assert not bool(loss.sample_points(torch.ones(3, dtype=torch.long))[1].any())
        assert loss(sphere_sdf, torch.ones(3, dtype=torch.long)).item() == 0.0
        assert loss(sphere_sdf, torch.zeros(3, dtype=torch.long)).item() != 0.0


def test_learnable_weight_starts_at_lambda_and_is_trained():
    loss = PointCloudSDFLoss(_two_image_cloud(), weight=0.1, learnable_weight=True)
    assert loss.current_weight().item() == pytest.approx(0.1)
    assert [name for name, _ in loss.named_parameters()] == ["log_sigma"]
    value = loss(sphere_sdf, torch.ones(2, dtype=torch.long))
    value.backward()
    assert loss.log_sigma.grad is not None
