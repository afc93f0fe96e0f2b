"""The camera optimizer: its corrections are the poses (and focal lengths) it reports, and
photometric error alone brings a perturbed photo back to its true pose."""

import math

import pytest
import torch

from cpast_studio.cameras.camera_optimizer import CameraOptimizer, CameraOptimizerConfig, so3_exp
from cpast_studio.cameras.cameras import Cameras

SIZE = 32  # pixels a side


def look_at(centre, target) -> torch.Tensor:  # [3, 4], OpenCV axes (x right, y down, z forward)
    centre, target = torch.tensor(centre, dtype=torch.float32), torch.tensor(target, dtype=torch.float32)
    forward = torch.nn.functional.normalize(target - centre, dim=0)
    right = torch.nn.functional.normalize(torch.linalg.cross(forward, torch.tensor([0.0, 0.0, 1.0])), dim=0)
    down = torch.linalg.cross(forward, right)
    return torch.cat([torch.stack([right, down, forward], dim=1), centre[:, None]], dim=1)


def cameras_at(poses: torch.Tensor, focal: float = 30.0) -> Cameras:
    count = poses.shape[0]
    full = lambda value: torch.full((count,), value)  # noqa: E731
    return Cameras(camera_to_worlds=poses, fx=full(focal), fy=full(focal), cx=full(SIZE / 2), cy=full(SIZE / 2),
                   width=full(SIZE).long(), height=full(SIZE).long(), distortion_params=torch.zeros(count, 4))


def pixel_rays(cameras: Cameras, camera_index: int):
    return cameras.rays_for_image(camera_index)


def corner_texture(origins: torch.Tensor, directions: torch.Tensor) -> torch.Tensor:  # [r]
    """Where rays from inside the positive octant leave it (the walls x=0, y=0 and the floor z=0
    of a room's corner), a smooth texture: a scene that is not a plane, so a pose is unambiguous."""
    distances = torch.where(directions < 0, -origins / directions.clamp(max=-1e-6), torch.full_like(origins, 1e6))
    hits = origins + directions * distances.min(dim=-1, keepdim=True).values
    x, y, z = hits.unbind(-1)
    return torch.sin(7 * x + 3 * y) + torch.cos(5 * y - 4 * z) + torch.sin(6 * z + 2 * x)


def rotation_angle_deg(a: torch.Tensor, b: torch.Tensor) -> float:
    cosine = ((torch.trace(a.T @ b) - 1) / 2).clamp(-1, 1)
    return math.degrees(float(torch.arccos(cosine)))


def test_off_changes_nothing_and_has_no_parameters():
    optimizer = CameraOptimizer(CameraOptimizerConfig(mode="off"), num_cameras=2)
    rays = pixel_rays(cameras_at(torch.stack([look_at((2, 2, 2), (0, 0, 0))] * 2)), 1)
    assert optimizer.apply_to_raybundle(rays) is rays
    assert list(optimizer.parameters()) == [] and optimizer.get_loss_dict() == {}


@pytest.mark.parametrize("optimize_focal", [False, True])
def test_corrected_rays_are_those_of_the_reported_cameras(optimize_focal):
    """Rays with the corrections applied are the rays of the refined poses (and focal lengths)."""
    poses = torch.stack([look_at((2, 2, 2), (0, 0, 0)), look_at((3, 1, 2), (0, 0, 0.5))])
    optimizer = CameraOptimizer(CameraOptimizerConfig(mode="SO3xR3", optimize_focal=optimize_focal), 2, poses)
    with torch.no_grad():
        optimizer.pose_adjustment[1] = torch.tensor([0.05, -0.02, 0.03, 0.0, 0.0, math.radians(2.0)])
        if optimize_focal:
            optimizer.log_focal_scale[1] = math.log(1.1)
    refined_poses = optimizer.refined_camera_to_worlds(poses)
    assert rotation_angle_deg(poses[1, :, :3], refined_poses[1, :, :3]) == pytest.approx(2.0, abs=1e-3)
    assert torch.allclose(refined_poses[1, :, 3] - poses[1, :, 3], torch.tensor([0.05, -0.02, 0.03]))
    assert torch.equal(refined_poses[0], poses[0])
    refined = cameras_at(refined_poses, focal=30.0 * (1.1 if optimize_focal else 1.0))
    corrected = optimizer.apply_to_raybundle(pixel_rays(cameras_at(poses), 1))
    expected = pixel_rays(refined, 1)
    assert torch.allclose(corrected.origins, expected.origins, atol=1e-6)
    assert torch.allclose(corrected.directions, expected.directions, atol=1e-5)
    assert not torch.allclose(corrected.directions, pixel_rays(cameras_at(poses), 1).directions, atol=1e-3)


def test_so3_exp_is_a_rotation_by_the_vectors_length():
    vector = torch.tensor([[0.3, -0.2, 0.5]])
    rotation = so3_exp(vector)[0]
    assert torch.allclose(rotation @ rotation.T, torch.eye(3), atol=1e-6)
    assert torch.allclose(rotation @ vector[0], vector[0], atol=1e-6)  # the axis stays
    assert rotation_angle_deg(torch.eye(3), rotation) == pytest.approx(math.degrees(float(vector.norm())), abs=1e-3)


@pytest.mark.parametrize("optimize_focal", [False, True])
def test_photometric_error_brings_a_perturbed_photo_back_to_its_pose(optimize_focal):
    true_pose = look_at((2.0, 1.6, 1.4), (0.2, 0.1, 0.3))
    axis = torch.nn.functional.normalize(torch.tensor([1.0, -2.0, 0.5]), dim=0)
    start_pose = true_pose.clone()
    start_pose[:, :3] = so3_exp((axis * math.radians(2.0))[None])[0] @ true_pose[:, :3]
    start_pose[:, 3] += torch.tensor([0.04, -0.03, 0.02])
    true_focal = 30.0
    start_focal = true_focal * (1.08 if optimize_focal else 1.0)
    photo_rays = pixel_rays(cameras_at(true_pose[None], true_focal), 0)
    photo = corner_texture(photo_rays.origins, photo_rays.directions)  # [r]
    start_rays = pixel_rays(cameras_at(start_pose[None], start_focal), 0)
    config = CameraOptimizerConfig(mode="SO3xR3", optimize_focal=optimize_focal, trans_l2_penalty=0.0, rot_l2_penalty=0.0,
                                   focal_l2_penalty=0.0)
    optimizer = CameraOptimizer(config, 1, start_pose[None])
    steps = 1600 if optimize_focal else 800  # a longer focal length and a step back look nearly alike: slower
    adam = torch.optim.Adam(optimizer.parameters(), lr=5e-3)
    decay = torch.optim.lr_scheduler.LambdaLR(adam, lambda step: 1.0 - 0.95 * step / steps)
    errors = []
    for _ in range(steps):
        rays = optimizer.apply_to_raybundle(start_rays)
        error = ((corner_texture(rays.origins, rays.directions) - photo) ** 2).mean()
        errors.append(float(error.detach()))
        adam.zero_grad()
        error.backward()
        adam.step()
        decay.step()
    assert errors[-1] < 1e-3 * errors[0]
    refined = optimizer.refined_camera_to_worlds(start_pose[None])[0]
    assert rotation_angle_deg(refined[:, :3], true_pose[:, :3]) < 0.05  # from 2 degrees
    assert float((refined[:, 3] - true_pose[:, 3]).norm()) < 0.004  # from 0.054
    if optimize_focal:  # the focal length found: the start's times the scale
        assert start_focal * float(optimizer.focal_scales()[0]) == pytest.approx(true_focal, rel=0.005)
