"""World frame and COLMAP-style outputs: binary sparse model, fused.ply(.vis), photos, masks.

The scene is built in a local frame (metres, z up) and everything written is
mapped to a random "COLMAP world" frame by a similarity transform
x_world = scale * R @ x_local + t, as an SfM reconstruction would be.
"""

import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2  # noqa: F401  (must be imported before pycolmap)
import numpy as np
import pycolmap
from scipy.spatial.transform import Rotation


@dataclass
class WorldTransform:
    scale: float
    rotation: np.ndarray  # [3, 3]
    translation: np.ndarray  # [3]

    @classmethod
    def sample(cls, rng, building_size):
        rotation = Rotation.random(random_state=int(rng.integers(2**31))).as_matrix()
        scale = rng.uniform(3, 10)
        direction = rng.normal(size=3)
        translation = direction / np.linalg.norm(direction) * rng.uniform(3, 8) * scale * building_size
        return cls(float(scale), rotation, translation)

    def points(self, local):
        """World points [num, 3] of local points [num, 3]."""
        return self.scale * local @ self.rotation.T + self.translation

    def directions(self, local):
        return local @ self.rotation.T

    def cam_from_world(self, view):
        """pycolmap.Rigid3d of a view; camera coordinates are in world units."""
        rotation = view.rotation @ self.rotation.T  # cam_from_world rotation
        translation = -rotation @ self.points(view.center[None])[0]
        return pycolmap.Rigid3d(pycolmap.Rotation3d(rotation), translation)

    def matrix(self):
        """4x4 world_from_local."""
        out = np.eye(4)
        out[:3, :3] = self.scale * self.rotation
        out[:3, 3] = self.translation
        return out

    def to_json(self):
        return {
            "scale": self.scale,
            "rotation": self.rotation.tolist(),
            "translation": self.translation.tolist(),
            "world_from_local": self.matrix().tolist(),
            "up_direction_world": self.rotation[:, 2].tolist(),
        }


def write_sparse_model(path, views, names, world, sparse, rng, unmatched_keypoint_fraction=0.2):
    """COLMAP binary model (cameras, images, points3D; pycolmap 4 adds rigs and frames).

    Each view gets its own camera (camera_id == image_id) and a trivial rig and
    frame. Image keypoints are the track observations in random order plus
    some unmatched keypoints (point3D_id invalid), as in a real model.
    """
    reconstruction = pycolmap.Reconstruction()
    keypoints = [[] for _ in views]  # per view: [(xy [2], point index or -1)]
    for point_index, track in enumerate(sparse.tracks):
        for view_index, xy in track:
            keypoints[view_index].append((xy, point_index))
    point2d_index = {}  # (view index, point index) -> position in the image's points2D
    for v, (view, name) in enumerate(zip(views, names)):
        reconstruction.add_camera_with_trivial_rig(view.camera)
        num_unmatched = int(len(keypoints[v]) * unmatched_keypoint_fraction)
        extra = rng.uniform([0, 0], [view.width, view.height], size=(num_unmatched, 2))
        entries = keypoints[v] + [(xy, -1) for xy in extra]
        entries = [entries[i] for i in rng.permutation(len(entries))]
        for position, (_, point_index) in enumerate(entries):
            if point_index >= 0:
                point2d_index[(v, point_index)] = position
        points2d = pycolmap.Point2DList([pycolmap.Point2D(np.asarray(xy, dtype=np.float64)) for xy, _ in entries])
        image = pycolmap.Image(name=name, points2D=points2d, camera_id=view.image_id, image_id=view.image_id)
        reconstruction.add_image_with_trivial_frame(image, world.cam_from_world(view))
    world_points = world.points(sparse.points)
    for point_index, (xyz, color, track) in enumerate(zip(world_points, sparse.colors, sparse.tracks)):
        elements = pycolmap.Track()
        for view_index, _ in track:
            elements.add_element(views[view_index].image_id, point2d_index[(view_index, point_index)])
        reconstruction.add_point3D(xyz, elements, color)
    reconstruction.update_point_3d_errors()
    Path(path).mkdir(parents=True, exist_ok=True)
    reconstruction.write_binary(str(path))
    return reconstruction


def copy_model(source, destination):
    Path(destination).mkdir(parents=True, exist_ok=True)
    for file in Path(source).iterdir():
        shutil.copy(file, Path(destination) / file.name)


def write_fused_ply(path, points, normals, colors):
    """binary_little_endian PLY with COLMAP fusion's vertex layout."""
    vertex = np.zeros(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("nx", "<f4"), ("ny", "<f4"),
                                          ("nz", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    for axis, name in enumerate("xyz"):
        vertex[name] = points[:, axis]
        vertex["n" + name] = normals[:, axis]
    for channel, name in enumerate(("red", "green", "blue")):
        vertex[name] = colors[:, channel]
    properties = "".join(f"property float {n}\n" for n in ("x", "y", "z", "nx", "ny", "nz"))
    properties += "".join(f"property uchar {n}\n" for n in ("red", "green", "blue"))
    header = f"ply\nformat binary_little_endian 1.0\nelement vertex {len(points)}\n{properties}end_header\n"
    with open(path, "wb") as file:
        file.write(header.encode("ascii"))
        file.write(vertex.tobytes())


def write_fused_vis(path, view_lists, chunk_points=1_000_000):
    """COLMAP's fused.ply.vis: uint64 count, then per point uint32 n and n uint32 image positions.

    `view_lists`: one index array per point, or an int array [num_points, k] (k images each),
    which is written in chunks without a Python loop over the points (millions of them)."""
    with open(path, "wb") as file:
        file.write(np.array([len(view_lists)], dtype="<u8").tobytes())
        if isinstance(view_lists, np.ndarray) and view_lists.ndim == 2:
            for start in range(0, len(view_lists), chunk_points):
                chunk = view_lists[start : start + chunk_points]  # [n, k]
                counts = np.full((len(chunk), 1), chunk.shape[1])
                file.write(np.concatenate([counts, chunk], axis=1).astype("<u4").tobytes())
            return
        for indices in view_lists:
            file.write(np.concatenate([[len(indices)], indices]).astype("<u4").tobytes())


def write_photo(path, photo, file_format, jpeg_quality=90):
    """Write a uint8 [H, W] or RGB [H, W, 3] photo; works for non-ASCII paths."""
    pixels = photo if photo.ndim == 2 else cv2.cvtColor(photo, cv2.COLOR_RGB2BGR)
    params = [cv2.IMWRITE_JPEG_QUALITY, jpeg_quality] if file_format == "jpg" else []
    ok, buffer = cv2.imencode("." + file_format, pixels, params)
    assert ok, path
    Path(path).write_bytes(buffer.tobytes())
