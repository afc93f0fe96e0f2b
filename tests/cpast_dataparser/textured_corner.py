"""Rendered photos of a textured corner (the floor z=0 and the walls x=0 and y=0, each a gray
texture of noise, discs and bars): what ns-process-data's tests pose and match, with the true
camera z of every pixel."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pycolmap

from cpast_studio.data.image_io import write_image

SIDE = 10.0  # the floor z=0 and the walls x=0 and y=0 span [0, SIDE] in world units
TEXELS = 1024  # texture pixels along SIDE
NUM_VIEWS = 10
SIZES = ((480, 360), (400, 400), (360, 480))  # (width, height): photos of different cameras
MASKED = "img_03.png"
NAMES = ["Théâtre 1908 vue 0.png", "carte postale 1.jpg", "fonds Dupont/épreuve 2.png"] + [
    f"img_{i:02d}.{'jpg' if i % 4 == 1 else 'png'}" for i in range(3, NUM_VIEWS)
]


def plane_texture(rng) -> np.ndarray:
    """[TEXELS, TEXELS] float32 gray: noise at three scales under random discs and bars."""
    texture = sum(cv2.resize(rng.random((cells, cells), dtype=np.float32), (TEXELS, TEXELS), interpolation=cv2.INTER_CUBIC)
                  for cells in (8, 32, 128))
    texture = 40 + 160 * (texture - texture.min()) / np.ptp(texture)
    for _ in range(600):
        x, y = (int(v) for v in rng.integers(0, TEXELS, 2))
        size, shade = int(rng.integers(4, 40)), int(rng.integers(0, 256))
        if rng.random() < 0.5:
            cv2.circle(texture, (x, y), size, shade, -1)
        else:
            cv2.rectangle(texture, (x, y), (x + size, y + size // 2), shade, -1)
    return texture


def render(camera, cam_from_world: np.ndarray, textures, supersample: int = 1) -> np.ndarray:
    """uint8 [H, W]: the nearest textured plane along each pixel's ray (through the camera's
    distortion), the sky elsewhere; pixel centers at +0.5 like COLMAP."""
    value, _ = trace(camera, cam_from_world, textures, supersample)
    image = cv2.resize(value, (camera.width, camera.height), interpolation=cv2.INTER_AREA)
    return np.clip(image, 0, 255).astype(np.uint8)


def true_depth(camera, cam_from_world: np.ndarray) -> np.ndarray:
    """float [H, W]: camera z of the nearest plane at each pixel center, inf where the sky is."""
    _, depth = trace(camera, cam_from_world, [np.zeros((TEXELS, TEXELS), np.float32)] * 3)
    return depth


def trace(camera, cam_from_world: np.ndarray, textures, supersample: int = 1):
    """(texture value [h, w] float32, camera z [h, w]) along the rays of `supersample`^2 points
    per pixel (the sky: 210 and inf)."""
    width, height = camera.width * supersample, camera.height * supersample
    u, v = np.meshgrid((np.arange(width) + 0.5) / supersample, (np.arange(height) + 0.5) / supersample)
    pixels = np.stack([u.ravel(), v.ravel()], axis=1)  # [N, 2]
    rotation, translation = cam_from_world[:, :3], cam_from_world[:, 3]
    directions = np.c_[camera.cam_from_img(pixels), np.ones(len(pixels))] @ rotation  # [N, 3] world
    origin = -rotation.T @ translation
    nearest, value = np.full(len(pixels), np.inf), np.full(len(pixels), 210.0, np.float32)
    for axis, texture in enumerate(textures):  # the plane where coordinate `axis` is 0
        with np.errstate(divide="ignore", invalid="ignore"):
            distance = -origin[axis] / directions[:, axis]
        texel = (origin + distance[:, None] * directions)[:, [a for a in range(3) if a != axis]] * (TEXELS / SIDE)
        hit = (distance > 0) & (distance < nearest) & np.all((texel >= 0) & (texel < TEXELS - 1), axis=1)
        maps = [texel[:, i].astype(np.float32).reshape(height, width) for i in (0, 1)]
        nearest[hit], value[hit] = distance[hit], cv2.remap(texture, *maps, cv2.INTER_LINEAR).ravel()[hit]
    return value.reshape(height, width), nearest.reshape(height, width)  # directions have camera z 1: distance is z


def corner_views(rng):
    """(camera, cam_from_world [3, 4]) per view: around the corner's inside over 50 degrees,
    each with its own focal length, principal point and radial distortion."""
    target = np.array([SIDE / 3, SIDE / 3, SIDE / 5])
    views = []
    for index, azimuth in enumerate(np.deg2rad(np.linspace(20, 70, NUM_VIEWS))):
        elevation, distance = np.deg2rad(rng.uniform(25, 40)), rng.uniform(1.3, 1.6) * SIDE
        center = target + distance * np.array([np.cos(azimuth) * np.cos(elevation), np.sin(azimuth) * np.cos(elevation), np.sin(elevation)])
        forward = target + rng.normal(0, 0.3, 3) - center
        forward /= np.linalg.norm(forward)
        right = np.cross(forward, [0.0, 0.0, 1.0])
        right /= np.linalg.norm(right)
        rotation = np.stack([right, np.cross(forward, right), forward])  # rows: x right, y down, z forward
        width, height = SIZES[index % len(SIZES)]
        focal = rng.uniform(0.9, 1.3) * max(width, height)
        camera = pycolmap.Camera.create_from_model_name(index + 1, "SIMPLE_RADIAL", focal, width, height)
        camera.params = [focal, width / 2 + rng.uniform(-4, 4), height / 2 + rng.uniform(-4, 4), rng.uniform(-0.05, 0.05)]
        views.append((camera, np.c_[rotation, -rotation @ center]))
    return views


def write_corner_photos(folder: Path):
    """The photos (gray, some as RGB, some JPEG; one behind a masked occluder) and masks/ in
    `folder`; returns {name: (pycolmap.Camera, true cam_from_world [3, 4])} and the occluder box
    (x0, y0, x1, y1) of the masked photo."""
    rng = np.random.default_rng(0)
    textures = [plane_texture(rng) for _ in range(3)]
    truth = {}
    for name, (camera, cam_from_world) in zip(NAMES, corner_views(rng)):
        photo = render(camera, cam_from_world, textures)
        photo = np.clip(photo * rng.uniform(0.8, 1.2) + rng.normal(0, 3, photo.shape), 0, 255).astype(np.uint8)
        if name == MASKED:
            box = (camera.width * 2 // 5, camera.height // 3, camera.width * 2 // 3, camera.height * 4 // 5)
            photo[box[1]:box[3], box[0]:box[2]] = rng.integers(0, 2, (box[3] - box[1], box[2] - box[0])) * 255  # a textured passer-by
            keep = np.ones(photo.shape, dtype=bool)
            keep[box[1]:box[3], box[0]:box[2]] = False
            write_image(folder / "masks" / f"{name}.png", keep)
        write_image(folder / name, np.repeat(photo[..., None], 3, axis=2) if name.endswith(".jpg") else photo)
        truth[name] = (camera, cam_from_world)
    write_image(folder / "masks" / "lost photo.jpg.png", np.ones((10, 10), dtype=bool))  # a mask of no photo
    return truth, box


def write_true_model(folder: Path, views: dict, num_points: int = 1500, seed: int = 0):
    """The COLMAP binary model of `views` ({name: (camera, cam_from_world)}, image_ids in order
    from 1) with the true poses and sparse points on the three planes, each tracked by the photos
    that see it (unoccluded, in frame; keypoints through the distortion, no noise)."""
    rng = np.random.default_rng(seed)
    reconstruction = pycolmap.Reconstruction()
    on_planes = rng.uniform(0.2, SIDE - 0.2, (num_points, 3))
    on_planes[np.arange(num_points), rng.integers(0, 3, num_points)] = 0.0  # one coordinate 0: on a plane
    keypoints, tracks = {}, [[] for _ in range(num_points)]
    for image_id, (name, (camera, pose)) in enumerate(views.items(), start=1):
        local = on_planes @ pose[:, :3].T + pose[:, 3]
        pixels = camera.img_from_cam(local, check_cheirality=False)
        inside = (local[:, 2] > 0) & (pixels >= 0).all(axis=1) & (pixels[:, 0] < camera.width) & (pixels[:, 1] < camera.height)
        depth = true_depth(camera, pose)
        column, row = (np.clip(pixels[:, i], 0, size - 1).astype(int) for i, size in ((0, camera.width), (1, camera.height)))
        seen = np.flatnonzero(inside & (local[:, 2] <= depth[row, column] * 1.02))
        keypoints[image_id] = pixels[seen]
        for position, point in enumerate(seen):
            tracks[point].append((image_id, position))
        camera.camera_id = image_id
        reconstruction.add_camera_with_trivial_rig(camera)
        image = pycolmap.Image(name=name, keypoints=keypoints[image_id], camera_id=image_id, image_id=image_id)
        reconstruction.add_image_with_trivial_frame(image, pycolmap.Rigid3d(pose))
    for point, track_elements in enumerate(tracks):
        if len(track_elements) >= 2:
            track = pycolmap.Track()
            for image_id, position in track_elements:
                track.add_element(image_id, position)
            reconstruction.add_point3D(on_planes[point], track, np.array([128, 128, 128], dtype=np.uint8))
    folder.mkdir(parents=True, exist_ok=True)
    reconstruction.write_binary(str(folder))
    return reconstruction
