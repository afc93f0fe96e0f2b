"""The foreground sphere's ray distances, and their gradients (the camera optimizer moves rays)."""

import torch

from cpast_studio.data.scene_box import SceneBox


def test_near_far_and_their_gradients_for_rays_that_cross_touch_and_miss_the_sphere():
    box = SceneBox(torch.tensor([[-1.0] * 3, [1.0] * 3]))
    # through the centre; tangent (chord exactly 0); past the top
    origins = torch.tensor([[0.0, 0.0, -3.0], [0.0, 1.0, -3.0], [0.0, 2.0, -3.0]], requires_grad=True)
    directions = torch.tensor([[0.0, 0.0, 1.0]] * 3, requires_grad=True)
    nears, fars = box.near_far_in_sphere(origins, directions)
    assert torch.allclose(nears[:, 0], torch.tensor([2.0, 3.0, 3.0])) and torch.allclose(fars[:, 0], torch.tensor([4.0, 3.0, 3.0]))
    (nears + 2 * fars).sum().backward()
    assert torch.isfinite(origins.grad).all() and torch.isfinite(directions.grad).all()  # a NaN here stops a pose refinement
    assert torch.allclose(origins.grad[0], torch.tensor([0.0, 0.0, -3.0]))  # both distances shrink as the camera moves in
