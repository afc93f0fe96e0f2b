"""The free-space loss: the SDF stays positive between a camera and the points it sees."""

import numpy as np
import torch

from cpast_method.losses.free_space_loss import FreeSpaceSDFLoss
from cpast_studio.data.point_cloud import VisiblePointCloud
from cpast_studio.data.scene_box import SceneBox

UNIT_SPHERE = SceneBox(aabb=torch.tensor([[-1.0] * 3, [1.0] * 3]), sphere_radius=1.0)


def _wall_seen_by_one_camera():
    """Points on the plane x = 0.5 (a wall), seen by a camera at x = -3 (outside the unit sphere)."""
    rng = np.random.default_rng(0)
    wall = np.concatenate([np.full((200, 1), 0.5), rng.uniform(-0.3, 0.3, (200, 2))], axis=1).astype(np.float32)
    cloud = VisiblePointCloud.from_lists(wall, np.zeros((200, 3), np.uint8), [np.arange(200)])
    return cloud, torch.tensor([[-3.0, 0.0, 0.0]])


def wall_sdf(positions):  # the wall's solid side is x > 0.5
    return 0.5 - positions[:, :1]


def test_free_positions_lie_between_the_camera_and_the_points_inside_the_sphere():
    cloud, cameras = _wall_seen_by_one_camera()
    loss = FreeSpaceSDFLoss(cloud, cameras, UNIT_SPHERE, num_samples=2000, surface_margin=0.05)
    positions, valid = loss.sample_free_positions(torch.zeros(4, dtype=torch.long))
    assert bool(valid.all())
    assert positions[:, 0].max().item() < 0.5 - 0.049  # never closer to the wall than the margin (rays nearly square to it)
    assert positions.norm(dim=-1).max().item() <= 1.0 + 1e-5  # never outside the scene sphere
    assert (positions[:, 0] < 0).float().mean().item() > 0.2  # the whole segment is covered, up to the sphere
    # on segments from the camera at x = -3 to the wall's points (|y|, |z| <= 0.3 at x = 0.5): inside that cone
    assert (positions[:, 1:].abs() <= 0.3 * (positions[:, :1] + 3.0) / 3.5 + 1e-5).all()


def test_a_correct_surface_costs_nothing_and_a_blob_in_front_of_it_is_pushed_out():
    cloud, cameras = _wall_seen_by_one_camera()
    loss = FreeSpaceSDFLoss(cloud, cameras, UNIT_SPHERE, weight=0.5, num_samples=4000)
    images = torch.zeros(8, dtype=torch.long)
    assert loss(wall_sdf, images).item() == 0.0
    # A solid ball of radius 0.2 at x = 0 stands between the camera and the wall.
    blob_radius = torch.tensor(0.2, requires_grad=True)

    def wall_and_blob(positions):
        return torch.minimum(wall_sdf(positions), positions.norm(dim=-1, keepdim=True) - blob_radius)

    value = loss(wall_and_blob, images)
    assert value.item() > 0.0
    value.backward()
    assert blob_radius.grad.item() > 0  # shrinking the blob lowers the loss


def test_points_outside_the_sphere_and_images_that_see_nothing_add_no_loss():
    outside = VisiblePointCloud.from_lists(np.array([[1.5, 0, 0]], np.float32), np.zeros((1, 3), np.uint8),
                                           [np.array([0]), np.array([], np.int64)])
    loss = FreeSpaceSDFLoss(outside, torch.tensor([[-3.0, 0, 0], [3.0, 0, 0]]), UNIT_SPHERE, num_samples=64)
    always_solid = lambda positions: -torch.ones(len(positions), 1)  # noqa: E731
    assert loss(always_solid, torch.tensor([0, 1])).item() == 0.0
    assert not bool(loss.sample_free_positions(torch.tensor([1]))[1].any())

