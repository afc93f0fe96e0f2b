"""Per-photo foreground occluders: passers-by and motor cars.

They stand on the ground between one camera and the building, are rendered
into that photo only (so they are no part of the ground truth) and are what
the photo's mask marks as "ignore".
"""

import numpy as np

from .materials import Material
from .primitives import cylinder, polyhedron, sphere_cap

CLOTHES = ((0.12, 0.12, 0.14), (0.30, 0.22, 0.15), (0.55, 0.12, 0.10), (0.20, 0.25, 0.40), (0.45, 0.42, 0.38))
CAR_PAINT = ((0.05, 0.05, 0.06), (0.10, 0.22, 0.14), (0.35, 0.08, 0.08), (0.15, 0.18, 0.30))
SKIN = (0.78, 0.60, 0.48)


def oriented_box(center_xy, length, width, z0, z1, yaw, **kwargs):
    """Box of the given footprint rotated by yaw about the vertical axis."""
    c, s = np.cos(yaw), np.sin(yaw)
    half = np.array([[sx * length / 2, sy * width / 2] for sx in (-1, 1) for sy in (-1, 1)])  # [4, 2]
    footprint = np.asarray(center_xy) + half @ np.array([[c, s], [-s, c]])
    corners = [(x, y, z) for x, y in footprint for z in (z0, z1)]
    return polyhedron(corners, **kwargs)


def person(base_xy, rng):
    """Standing figure: a coat (cylinder) and a head (ball), about 1.75 m tall."""
    coat = Material(CLOTHES[rng.integers(len(CLOTHES))])
    height = rng.uniform(1.6, 1.85)
    body = cylinder(base_xy, rng.uniform(0.22, 0.3), 0.0, height - 0.27, sections=16, material=coat, part="person")
    head_center = (base_xy[0], base_xy[1], height - 0.13)
    head = sphere_cap(head_center, 0.13, height - 0.26, rings=6, sections=12, material=Material(SKIN), part="person")
    return [body, head]


def car(base_xy, rng):
    """Period motor car: a body box and a cabin box, random heading."""
    paint = Material(CAR_PAINT[rng.integers(len(CAR_PAINT))])
    yaw = rng.uniform(0, np.pi)
    body = oriented_box(base_xy, 4.2, 1.8, 0.3, 1.05, yaw, material=paint, part="car")
    cabin = oriented_box(base_xy, 2.2, 1.6, 1.05, 1.7, yaw, material=Material((0.08, 0.08, 0.09)), part="car")
    return [body, cabin]


def place_occluder(rng, view, building, attempts=40):
    """Solids of one occluder standing well inside the view's frame, or [] if none fits."""
    forward = view.rotation[2, :2] / np.linalg.norm(view.rotation[2, :2])
    right = np.array([forward[1], -forward[0]])
    lo, hi = building.horizontal_bbox()
    focal = view.camera.mean_focal_length()
    for _ in range(attempts):
        kind = "person" if rng.random() < 0.6 else "car"
        along = rng.uniform(5, 13) if kind == "person" else rng.uniform(9, 20)
        lateral = rng.uniform(-0.35, 0.35) * along * (view.width / 2) / focal
        base_xy = view.center[:2] + along * forward + lateral * right
        if np.all(base_xy > lo - 3) and np.all(base_xy < hi + 3):
            continue
        solids = person(base_xy, rng) if kind == "person" else car(base_xy, rng)
        if _well_in_frame(view, solids):
            return solids
    return []


def _well_in_frame(view, solids, min_height_px=14):
    points = np.concatenate([s.hull_points for s in solids])  # [num, 3]
    pixels, inside = view.project(points)
    if inside.mean() <= 0.6:
        return False
    return np.ptp(pixels[inside, 1]) >= min_height_px
