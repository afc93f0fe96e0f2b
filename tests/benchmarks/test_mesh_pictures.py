"""Pictures of points (render_points, which the dense benchmark draws its fused points with):
the nearest point wins a pixel, a splat covers its square, points behind the eye are not drawn."""

import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
from mesh_pictures import render_points  # noqa: E402

UP = np.array([0.0, 0.0, 1.0])
DIRECTION = np.array([1.0, 0.0, 0.0])  # the eye on +x, looking at the origin


def picture(points, colors, splat=1):
    normals = np.tile(DIRECTION, (len(points), 1))
    return render_points(np.asarray(points, float), normals, np.asarray(colors, float), np.zeros(3), 1.0, DIRECTION, UP,
                         size=64, splat=splat)


def test_the_nearest_point_wins_its_pixel_whatever_the_order():
    near, far = [0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]  # both on the line of sight
    red, blue = [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]
    for points, colors in (([near, far], [red, blue]), ([far, near], [blue, red])):
        image = picture(points, colors)
        drawn = np.argwhere((image != 255).any(axis=2))
        assert len(drawn) == 1 and tuple(drawn[0]) == (32, 32)
        assert image[32, 32, 0] > 0 and image[32, 32, 2] == 0


def test_a_splat_covers_its_square_and_points_behind_the_eye_are_not_drawn():
    behind = [4.0, 0.0, 0.0]  # the eye is at 3 (three radii out)
    image = picture([[0.0, 0.0, 0.0], behind], [[0.5, 0.5, 0.5]] * 2, splat=3)
    drawn = (image != 255).any(axis=2)
    assert drawn.sum() == 9 and drawn[32:35, 32:35].all()
