"""Tiny COLMAP datasets written by the tests: a pycolmap Reconstruction, photos, masks, dense points."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Dict, List, Optional, Sequence

import cv2  # before pycolmap: PNG writes break otherwise
import numpy as np
import pycolmap

from cpast_studio.data.image_io import write_image

CAMERA_PARAMS = {
    "SIMPLE_PINHOLE": [70.0, 40.0, 30.0],
    "PINHOLE": [70.0, 75.0, 41.0, 29.0],
    "SIMPLE_RADIAL": [70.0, 40.5, 30.5, -0.08],
    "RADIAL": [70.0, 40.5, 30.5, -0.08, 0.02],
    "OPENCV": [70.0, 74.0, 41.0, 29.5, -0.12, 0.03, 0.002, -0.0015],
}
WIDTH, HEIGHT = 80, 60


@dataclass
class SceneSpec:
    """What to write; the defaults give 6 images on a ring around a cloud of points."""

    num_images: int = 6
    camera_model: str = "OPENCV"
    image_ids: Optional[Sequence[int]] = None  # default 1..n
    names: Optional[Sequence[str]] = None  # default img_000.png ...
    points: Optional[np.ndarray] = None  # [P, 3] world points; default a cloud near CENTER
    world_rotation: np.ndarray = field(default_factory=lambda: np.eye(3))  # applied to the whole world
    world_offset: np.ndarray = field(default_factory=lambda: np.zeros(3))  # then added (georeferenced models)
    seed: int = 0


CENTER = np.array([1.0, -2.0, 0.5])


def look_at_cam_from_world(position: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:  # [3, 4]
    forward = target - position
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])  # rows: camera axes in world
    return np.concatenate([rotation, (-rotation @ position)[:, None]], axis=1)


def default_points(rng: np.random.Generator, count: int = 300) -> np.ndarray:
    return CENTER + rng.normal(0.0, 0.6, (count, 3))


def build_reconstruction(spec: SceneSpec):
    """(pycolmap.Reconstruction, points [P, 3] world, cam_from_worlds {image_id: [3, 4]})."""
    rng = np.random.default_rng(spec.seed)
    rotation, offset = spec.world_rotation, spec.world_offset
    points = spec.points if spec.points is not None else default_points(rng) @ rotation.T + offset
    reconstruction = pycolmap.Reconstruction()
    camera = pycolmap.Camera.create_from_model_name(1, spec.camera_model, 70.0, WIDTH, HEIGHT)
    camera.params = CAMERA_PARAMS[spec.camera_model]
    reconstruction.add_camera_with_trivial_rig(camera)
    image_ids = list(spec.image_ids or range(1, spec.num_images + 1))
    names = list(spec.names or [f"img_{i:03d}.png" for i in range(spec.num_images)])
    poses: Dict[int, np.ndarray] = {}
    for k, (image_id, name) in enumerate(zip(image_ids, names)):
        angle = 2 * np.pi * k / len(image_ids)
        position = rotation @ (CENTER + np.array([6 * np.cos(angle), 6 * np.sin(angle), 2.0])) + offset
        cam_from_world = look_at_cam_from_world(position, rotation @ CENTER + offset, rotation @ np.array([0, 0, 1.0]))
        in_camera = points @ cam_from_world[:, :3].T + cam_from_world[:, 3]  # [P, 3]
        keypoints = camera.img_from_cam(in_camera, check_cheirality=False) if len(points) else np.zeros((0, 2))
        image = pycolmap.Image(name=name, keypoints=keypoints, camera_id=1, image_id=image_id)
        pose = pycolmap.Rigid3d(cam_from_world)
        reconstruction.add_image_with_trivial_frame(image, pose)
        poses[image_id] = cam_from_world
    for p, xyz in enumerate(points):
        track = pycolmap.Track()
        for image_id in rng.choice(image_ids, size=min(3, len(image_ids)), replace=False):
            track.add_element(int(image_id), p)
        reconstruction.add_point3D(xyz, track, np.array([200, 100, p % 256], dtype=np.uint8))
    return reconstruction, points, poses


def write_model(reconstruction, folder: Path, binary: bool = True) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    if binary:
        reconstruction.write_binary(str(folder))
    else:
        reconstruction.write_text(str(folder))
    return folder


def write_photos(reconstruction, images_folder: Path, mode: str = "color") -> List[Path]:
    """One photo per model image at the camera's size: 'color' RGB noise or 'gray' single channel."""
    rng = np.random.default_rng(1)
    paths = []
    for image in reconstruction.images.values():
        camera = reconstruction.cameras[image.camera_id]
        shape = (camera.height, camera.width) if mode == "gray" else (camera.height, camera.width, 3)
        path = images_folder / image.name
        write_image(path, rng.integers(0, 256, shape, dtype=np.uint8))
        paths.append(path)
    return paths


def make_dataset(root: Path, spec: Optional[SceneSpec] = None, binary: bool = True, model_dir: str = "sparse/0"):
    """A data folder with a model in `model_dir` and photos; returns (root, reconstruction, points, poses)."""
    spec = spec or SceneSpec()
    reconstruction, points, poses = build_reconstruction(spec)
    write_model(reconstruction, root / model_dir, binary)
    write_photos(reconstruction, root / "images")
    return root, reconstruction, points, poses


def ply_bytes(positions: np.ndarray, colors: np.ndarray, fmt: str = "binary_little_endian", order=None) -> bytes:
    """A COLMAP-style fused.ply; `order` permutes the property list to test the header parser."""
    properties = [("x", "float", "f4"), ("y", "float", "f4"), ("z", "float", "f4"), ("nx", "float", "f4"),
                  ("ny", "float", "f4"), ("nz", "float", "f4"), ("red", "uchar", "u1"), ("green", "uchar", "u1"),
                  ("blue", "uchar", "u1")]  # fmt: skip
    if order is not None:
        properties = [properties[i] for i in order]
    header = f"ply\nformat {fmt} 1.0\ncomment written by a test\nelement vertex {len(positions)}\n"
    header += "".join(f"property {ply_type} {name}\n" for name, ply_type, _ in properties) + "end_header\n"
    values = {"x": positions[:, 0], "y": positions[:, 1], "z": positions[:, 2], "nx": 0, "ny": 0, "nz": 1,
              "red": colors[:, 0], "green": colors[:, 1], "blue": colors[:, 2]}  # fmt: skip
    if fmt == "ascii":
        columns = [np.broadcast_to(values[name], len(positions)) for name, _, _ in properties]
        lines = [" ".join(str(column[i]) for column in columns) for i in range(len(positions))]
        return (header + "\n".join(lines) + "\n").encode()
    byte_order = "<" if fmt == "binary_little_endian" else ">"
    table = np.zeros(len(positions), dtype=[(name, byte_order + code) for name, _, code in properties])
    for name, _, _ in properties:
        table[name] = values[name]
    return header.encode() + table.tobytes()


def vis_bytes(visible_images: Sequence[Sequence[int]]) -> bytes:
    """fused.ply.vis: uint64 count, then per point uint32 n and n uint32 image indices."""
    words: List[int] = []
    for indices in visible_images:
        words.append(len(indices))
        words.extend(indices)
    return np.uint64(len(visible_images)).tobytes() + np.array(words, dtype="<u4").tobytes()
