"""A generated archive at a real archive's size, in COLMAP's formats, for benchmarks/scale.py.

Cameras on a ring around a tower (radius 1.6, height 2), looking at it; photos of ~320 x 240,
most gray (one-channel JPEG or toned RGB), some color; a binary sparse model (pycolmap);
dense/fused.ply with `points` points on the tower and fused.ply.vis listing, for each point,
the `images_per_point` cameras nearest to it around the ring. Written with the demo
generator's COLMAP writers; the points and their lists are vectorized (millions in seconds).
Pictures are procedural (stripes and blocks that shift with the view): the load and the step
cost the same whatever the photos show.
"""

from __future__ import annotations

import json
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import cv2  # noqa: F401  (before pycolmap: PNG writes break otherwise)
import numpy as np
import pycolmap

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
sys.path.insert(0, str(EXAMPLES))
from synthetic.colmap_writer import WorldTransform, write_fused_ply, write_fused_vis, write_photo, write_sparse_model  # noqa: E402

RING_RADIUS, TOWER_RADIUS, TOWER_HEIGHT = 6.0, 1.6, 2.0
WIDTH, HEIGHT = 320, 240
SPARSE_POINTS_PER_PHOTO, SPARSE_TRACK_LENGTH = 60, 4
CHUNK_POINTS = 1_000_000


def ring_views(num_photos: int, rng: np.random.Generator) -> list:
    """Cameras evenly around the ring (a little height and size jitter), each looking at the axis."""
    views = []
    for index in range(num_photos):
        azimuth = 2 * np.pi * index / num_photos
        center = np.array([RING_RADIUS * np.cos(azimuth), RING_RADIUS * np.sin(azimuth), rng.uniform(0.6, 1.4)])
        forward = -np.array([center[0], center[1], 0.0]) / RING_RADIUS
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        down = np.cross(forward, right)
        width, height = (WIDTH, HEIGHT) if index % 5 else (HEIGHT, WIDTH)  # some portrait scans
        focal = 1.2 * max(width, height) * rng.uniform(0.95, 1.05)
        camera = pycolmap.Camera.create_from_model_name(index + 1, "SIMPLE_RADIAL", focal, width, height)
        camera.params = [focal, width / 2, height / 2, rng.uniform(-0.05, 0.05)]
        views.append(SimpleNamespace(image_id=index + 1, camera=camera, rotation=np.stack([right, down, forward]),
                                     center=center, width=width, height=height, azimuth=azimuth))
    return views


def tower_points(num_points: int, rng: np.random.Generator):
    """Points [n, 3] and normals [n, 3] on the tower's side, and their azimuths [n]."""
    azimuth = rng.uniform(0, 2 * np.pi, num_points)
    points = np.stack([TOWER_RADIUS * np.cos(azimuth), TOWER_RADIUS * np.sin(azimuth), rng.uniform(0, TOWER_HEIGHT, num_points)], 1)
    normals = np.stack([np.cos(azimuth), np.sin(azimuth), np.zeros(num_points)], 1)
    return points, normals, azimuth


def nearest_views(azimuth: np.ndarray, num_photos: int, count: int) -> np.ndarray:
    """[n, count] uint32: the `count` ring cameras nearest to each azimuth, sorted (as COLMAP lists them)."""
    nearest = np.rint(azimuth / (2 * np.pi) * num_photos).astype(np.int64)  # [n]
    lists = (nearest[:, None] + np.arange(count) - count // 2) % num_photos  # [n, count]
    return np.sort(lists, axis=1).astype(np.uint32)


def project(view, points: np.ndarray) -> np.ndarray:
    """Pixels [n, 2] of local points [n, 3] through the view's camera (with its distortion)."""
    camera_points = (points - view.center) @ view.rotation.T
    return view.camera.img_from_cam(np.ascontiguousarray(camera_points), check_cheirality=False)


def sparse_cloud(views: list, rng: np.random.Generator) -> SimpleNamespace:
    """SfM-like points: SPARSE_POINTS_PER_PHOTO per photo, each seen by SPARSE_TRACK_LENGTH neighbours."""
    num_points = SPARSE_POINTS_PER_PHOTO * len(views)
    points, _, azimuth = tower_points(num_points, rng)
    lists = nearest_views(azimuth, len(views), SPARSE_TRACK_LENGTH)  # [n, track]
    pixels = np.zeros(lists.shape + (2,))
    for view_index, view in enumerate(views):
        rows, columns = np.nonzero(lists == view_index)
        pixels[rows, columns] = project(view, points[rows])
    tracks = [[(int(v), pixels[p, c]) for c, v in enumerate(lists[p])] for p in range(num_points)]
    return SimpleNamespace(points=points, colors=rng.integers(60, 200, (num_points, 3), dtype=np.uint8), tracks=tracks)


def photo(view, rng: np.random.Generator, kind: str) -> np.ndarray:
    """A procedural picture: sky, a wall with windows that move with the view's azimuth, grain."""
    shift = view.azimuth * 200
    columns, rows = np.arange(view.width) + shift, np.arange(view.height)[:, None]  # [w], [h, 1]
    wall = (rows > 0.3 * view.height) & (np.sin(columns / 9.0) > -0.6)  # [h, w]
    windows = wall & (np.sin(columns / 4.0) > 0.7) & (np.sin(rows / 6.0) > 0.2)
    sky = 200.0 - 60 * rows / view.height  # [h, 1]
    grain = rng.integers(-8, 9, wall.shape, dtype=np.int16)
    luminance = np.clip(np.where(wall, 150.0, sky) - 90 * windows + grain, 0, 255).astype(np.uint8)
    if kind == "gray":
        return luminance
    tint = (1.0, 0.85, 0.65) if kind == "sepia" else (1.1, 0.8, 0.7)
    rgb = np.clip(luminance[..., None] * np.asarray(tint), 0, 255).astype(np.uint8)
    if kind == "color":
        rgb[..., 2] = np.where(wall, rgb[..., 2], 220)  # blue sky
    return rgb


def write_photos(folder: Path, views: list, names: list, seed: int) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    kinds = ["color" if i % 10 == 3 else "sepia" if i % 10 == 7 else "gray" for i in range(len(views))]

    def write(index: int) -> None:
        image = photo(views[index], np.random.default_rng(seed + index), kinds[index])
        write_photo(folder / names[index], image, "jpg")

    with ThreadPoolExecutor() as pool:
        list(pool.map(write, range(len(views))))


def write_dense(dense: Path, num_points: int, num_photos: int, images_per_point: int, rng: np.random.Generator) -> None:
    """fused.ply and fused.ply.vis, a million points at a time."""
    dense.mkdir(parents=True, exist_ok=True)
    points, normals, azimuth = tower_points(num_points, rng)
    colors = rng.integers(40, 220, (num_points, 3), dtype=np.uint8)
    write_fused_ply(dense / "fused.ply", points, normals, colors)
    del normals, colors
    write_fused_vis(dense / "fused.ply.vis", nearest_views(azimuth, num_photos, images_per_point), CHUNK_POINTS)


def generate(folder: Path, num_photos: int, num_points: int, images_per_point: int, seed: int = 0) -> dict:
    """Writes the archive under folder (unless the same one is there); returns its description."""
    description = {"photos": num_photos, "points": num_points, "images_per_point": images_per_point, "seed": seed}
    stamp = folder / "archive.json"
    if stamp.is_file() and json.loads(stamp.read_text()) == description:
        return description
    rng = np.random.default_rng(seed)
    views = ring_views(num_photos, rng)
    names = [f"scan_{index:05d}.jpg" for index in range(num_photos)]
    write_photos(folder / "images", views, names, seed)
    world = WorldTransform(1.0, np.eye(3), np.zeros(3))
    write_sparse_model(folder / "sparse" / "0", views, names, world, sparse_cloud(views, rng), rng)
    write_dense(folder / "dense", num_points, num_photos, images_per_point, rng)
    stamp.write_text(json.dumps(description))
    return description
