"""Live web viewer (viser): the training cameras with their photos, the dense points, and the
run's progress. Model rendering from the browser camera is not there yet (issue 5)."""

from __future__ import annotations

import contextlib
import socket
from typing import Dict

import numpy as np

from cpast_studio.configs.base_config import ViewerConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey

DEFAULT_PORT = 7007  # nerfstudio's


def free_port(host: str, first: int, attempts: int = 50) -> int:
    """`first`, or the next port that nothing listens on."""
    for port in range(first, first + attempts):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            if probe.connect_ex((host, port)) != 0:
                return port
    raise RuntimeError(f"no free port in {first}..{first + attempts - 1}")


def rotation_matrix_to_wxyz(rotation: np.ndarray) -> np.ndarray:  # [3, 3] -> [4]
    w = np.sqrt(max(1e-12, 1.0 + np.trace(rotation))) / 2.0
    x = (rotation[2, 1] - rotation[1, 2]) / (4 * w)
    y = (rotation[0, 2] - rotation[2, 0]) / (4 * w)
    z = (rotation[1, 0] - rotation[0, 1]) / (4 * w)
    quaternion = np.array([w, x, y, z])
    return quaternion / np.linalg.norm(quaternion)


class Viewer:
    """A viser server showing the scene of a pipeline; `update` is cheap and called every step."""

    def __init__(self, config: ViewerConfig, pipeline, max_points: int = 20000, update_every: int = 10):
        import viser

        self.update_every = update_every
        port = free_port(config.websocket_host, config.websocket_port or DEFAULT_PORT)
        self.server = viser.ViserServer(host=config.websocket_host, port=port)
        self.url = f"http://{config.websocket_host}:{port}"
        datamanager = pipeline.datamanager
        self._add_cameras(datamanager.train_cameras, datamanager.train_images)
        points = datamanager.train_dataparser_outputs.metadata.get(MetadataKey.DENSE_POINTS)
        if points is not None:
            self._add_points(points.positions.numpy(), points.colors.numpy(), max_points)
        self.status = self.server.gui.add_markdown("Starting ...")

    def _add_cameras(self, cameras, images) -> None:
        for index in range(len(cameras)):
            pose = cameras.camera_to_worlds[index].numpy()
            height, width = int(cameras.height[index]), int(cameras.width[index])
            fov = 2 * np.arctan2(height / 2, float(cameras.fy[index]))
            thumbnail = images[index].rgb[:: max(1, height // 64), :: max(1, width // 64)]
            self.server.scene.add_camera_frustum(
                f"/cameras/{index:04d}",
                fov=float(fov),
                aspect=width / height,
                scale=0.1,
                image=np.ascontiguousarray(thumbnail),
                wxyz=rotation_matrix_to_wxyz(pose[:, :3]),
                position=pose[:, 3],
            )

    def _add_points(self, positions: np.ndarray, colors: np.ndarray, max_points: int) -> None:
        keep = np.random.default_rng(0).permutation(len(positions))[:max_points]
        self.server.scene.add_point_cloud("/dense_points", positions[keep], colors[keep], point_size=0.005)

    @contextlib.contextmanager
    def training_step(self):
        """Wraps one training step (the trainer's hook for pausing and render locking)."""
        yield

    def update(self, step: int, max_steps: int, values: Dict[str, float], rays_per_second: float) -> None:
        if step % self.update_every:
            return
        losses = ", ".join(f"{name} {value:.4f}" for name, value in values.items() if name.endswith("loss"))
        self.status.content = f"**step** {step} / {max_steps}  \n{losses}"

    def stop(self) -> None:
        self.server.stop()
