"""A tiny COLMAP workspace of a box whose six faces have six colors, made with the demo scene's
own generator library (examples/synthetic): photos ray-cast through pycolmap cameras, a binary
sparse model with tracks, COLMAP-format dense points (fused.ply + .vis), all in a random
similarity "world" frame. Its true surface is known exactly (`distance_to_box`), and so is each
face's color, so a training run on it can be checked for what it learned."""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap: PNG writes break otherwise)
import numpy as np
import pycolmap

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))

from synthetic.colmap_writer import (  # noqa: E402
    WorldTransform, copy_model, write_fused_ply, write_fused_vis, write_photo, write_sparse_model)
from synthetic.observations import dense_cloud, sparse_cloud  # noqa: E402
from synthetic.primitives import box  # noqa: E402
from synthetic.render import Lighting, PhotoStyle, develop, render_view  # noqa: E402
from synthetic.views import View, look_at_rotation, max_normalized_radius  # noqa: E402

BOX_LO, BOX_HI = np.array([-0.8, -0.6, 9.5]), np.array([0.8, 0.6, 10.5])  # local metres, far above the far ground
BOX_CENTER = (BOX_LO + BOX_HI) / 2
FACE_NORMALS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], dtype=float)
FACE_ALBEDO = np.array([  # linear RGB, one hue each: a swap of any two channels changes some face's hue
    [0.60, 0.08, 0.06],  # +x red
    [0.10, 0.45, 0.10],  # -x green
    [0.08, 0.15, 0.60],  # +y blue
    [0.55, 0.45, 0.06],  # -y yellow
    [0.06, 0.40, 0.45],  # +z cyan
    [0.45, 0.08, 0.40],  # -z magenta
])
CHECKER_DARK = 0.7
"""The dark squares' share of a face's albedo."""
GAMMA = 2.2
"""The photos' development: what a face looks like in them is its albedo ** (1 / GAMMA)."""

# Views on a ring around the box, four above it and four below (every face is seen), two of
# them in color from opposite corners: between them they see all six faces; the rest are gray.
AZIMUTHS_DEG = (0, 45, 90, 135, 180, 225, 270, 315)
ELEVATIONS_DEG = (30, 30, -30, 30, -30, -30, 30, -30)
COLOR_VIEWS = (1, 5)  # (45, +30) sees +x, +y, +z; (225, -30) sees -x, -y, -z
EXPOSURES = (0.55, 1.8, 1.8, 0.55, 0.55, 0.55, 1.8, 1.8)  # 3-fold: the embeddings must absorb it
DISTANCE = 3.3  # metres from the box's center
WIDTH, HEIGHT, FOCAL = 64, 48, 60.0
SPARSE_POINTS, DENSE_POINTS = 300, 3000


class FaceColors:
    """A material (the generator's duck type): each face's albedo, times a checker of 0.2 m
    squares that gives the photos texture without changing any face's hue."""

    def albedo(self, points, normals):  # [n, 3], [n, 3] -> [n, 3]
        face = np.argmax(normals @ FACE_NORMALS.T, axis=1)
        checker = np.floor((points - BOX_LO) / 0.2).astype(int).sum(axis=1) % 2
        return FACE_ALBEDO[face] * np.where(checker == 1, CHECKER_DARK, 1.0)[:, None]


@dataclass
class BoxScene:
    root: Path
    world: WorldTransform  # local metres -> COLMAP world

    def to_local(self, world_points: np.ndarray) -> np.ndarray:  # [n, 3] COLMAP world -> [n, 3] local metres
        return (world_points - self.world.translation) / self.world.scale @ self.world.rotation

    def distance_to_box(self, world_points: np.ndarray) -> np.ndarray:  # [n, 3] -> [n], local metres
        """Exact distance of world points to the box's surface."""
        local = self.to_local(world_points)
        outside = np.maximum(BOX_LO - local, local - BOX_HI)  # [n, 3]
        return np.abs(np.linalg.norm(np.maximum(outside, 0), axis=1) + np.minimum(outside.max(axis=1), 0))

    def nearest_face(self, world_points: np.ndarray) -> np.ndarray:  # [n, 3] -> [n] index into FACE_NORMALS
        local = self.to_local(world_points)
        gaps = np.concatenate([BOX_HI - local, local - BOX_LO], axis=1)[:, [0, 3, 1, 4, 2, 5]]  # +x, -x, +y, ...
        return np.argmin(np.abs(gaps), axis=1)


def face_chromaticity() -> np.ndarray:  # [6, 3]: r, g, b / (r + g + b) of each face in the photos
    encoded = FACE_ALBEDO ** (1 / GAMMA)
    return encoded / encoded.sum(axis=1, keepdims=True)


def make_views() -> list:
    views = []
    for index, (azimuth, elevation) in enumerate(zip(np.radians(AZIMUTHS_DEG), np.radians(ELEVATIONS_DEG))):
        direction = np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
        center = BOX_CENTER + DISTANCE * direction
        camera = pycolmap.Camera.create_from_model_name(index + 1, "PINHOLE", FOCAL, WIDTH, HEIGHT)
        view = View(index + 1, camera, look_at_rotation(center, BOX_CENTER, 0.0), center, "full", elevation > 0)
        view.max_normalized_radius = max_normalized_radius(camera)
        views.append(view)
    return views


def photo_style(mode: str, exposure: float) -> PhotoStyle:
    """A clean development: no grain, blur or vignetting; gray photos panchromatic."""
    return PhotoStyle(mode=mode, file_format="png", exposure=exposure, gamma=GAMMA, contrast=1.0, black_level=0.0,
                      vignette=0.0, blur_sigma=0.0, grain=0.0, film_red_sensitivity=1.0, jpeg_quality=95)


def make_box_scene(root: Path) -> BoxScene:
    """Writes the workspace under root: images/, sparse/0, dense/{fused.ply, fused.ply.vis, sparse}."""
    rng_world, rng_photos, rng_dense, rng_sparse, rng_model = np.random.default_rng(0).spawn(5)
    solids = [box(BOX_LO, BOX_HI, material=FaceColors(), part="box")]
    views = make_views()
    lighting = Lighting(np.array([0.0, 0.0, 1.0]), sun_strength=0.0, ambient=1.0, overcast=True)  # shadowless sky light
    names = [f"view_{index:02d}.png" for index in range(len(views))]
    photos = []
    (root / "images").mkdir(parents=True, exist_ok=True)
    for index, (view, name) in enumerate(zip(views, names)):
        radiance = render_view(view, solids, [], lighting, "box", supersample=2).radiance
        style = photo_style("color" if index in COLOR_VIEWS else "gray", EXPOSURES[index])
        photos.append(develop(radiance, style, rng_photos))
        write_photo(root / "images" / name, photos[-1], "png")
    world = WorldTransform.sample(rng_world, float(np.max(BOX_HI - BOX_LO)))
    no_occluders = [[] for _ in views]
    bounds = (BOX_LO - 0.5, BOX_HI + 0.5)
    sparse = sparse_cloud(rng_sparse, views, solids, no_occluders, photos, SPARSE_POINTS, pixel_noise=0.3,
                          outlier_fraction=0.0, bounds=bounds)
    write_sparse_model(root / "sparse" / "0", views, names, world, sparse, rng_model)
    copy_model(root / "sparse" / "0", root / "dense" / "sparse")
    dense = dense_cloud(rng_dense, views, solids, no_occluders, photos, DENSE_POINTS, noise_std=0.003,
                        outlier_fraction=0.0, bounds=bounds)
    write_fused_ply(root / "dense" / "fused.ply", world.points(dense.points), world.directions(dense.normals), dense.colors)
    write_fused_vis(root / "dense" / "fused.ply.vis", dense.view_lists)
    return BoxScene(root, world)
