"""Live web viewer (viser): the training photos, the dense points, the scene sphere, the model
rendered from the browser's camera, the run's progress, pause / resume and a mesh button.

Everything is shown in the dataparser's normalized frame (the frame of the cameras, the points
and the model). The trainer calls `training_step()` around every step (it waits while paused
and keeps the viewer's renders off the model during the step), `update()` after it and `stop()`
at the end; ns-viewer shows a finished run (`checkpoint_step`)."""

from __future__ import annotations

import contextlib
import math
import socket
import sys
import threading
import time
import traceback
from typing import Dict, Optional

from cpast_studio.configs.base_config import ViewerConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.utils.camera_paths import view_names
from cpast_studio.viewer.mesh_preview import MeshCancelled, extract_preview_mesh
from cpast_studio.viewer.model_lock import ModelLock, PauseGate
from cpast_studio.viewer.panel import Panel
from cpast_studio.viewer.render_thread import RenderInputs, RenderThread
from cpast_studio.viewer.scene import add_dense_points, add_photo_frustums, add_scene_sphere, move_to_view, set_start_view
from cpast_studio.viewer.status import MovingAverage, StepRate, finished_status, training_status
from cpast_studio.viewer.view_cameras import ViewState

DEFAULT_PORT = 7007  # nerfstudio's
STATUS_PERIOD_S = 1.0  # the progress text changes at most this often (each change costs the browser)
FRUSTUM_SCALE = 0.08  # frustum size, times the scene sphere's radius
POINT_SIZE = 0.008  # dense point size, times the scene sphere's radius
MESH_POINTS_PER_RAY = 32  # SDF queries per mesh batch, per training ray: a batch is less work than a step


def free_port(host: str, first: int, attempts: int = 50) -> int:
    """`first`, or the next port that nothing listens on."""
    for port in range(first, first + attempts):
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            if probe.connect_ex((host, port)) != 0:
                return port
    raise RuntimeError(f"no free port in {first}..{first + attempts - 1}")


class Viewer:
    """A viser server showing a pipeline's scene and model; `update` is cheap, call it every step."""

    def __init__(self, config: ViewerConfig, pipeline, checkpoint_step: Optional[int] = None):
        import viser

        port = free_port(config.websocket_host, config.websocket_port or DEFAULT_PORT)
        self.server = viser.ViserServer(host=config.websocket_host, port=port, verbose=False)
        self.url = f"http://{config.websocket_host}:{port}"
        self.model = pipeline.model
        datamanager = pipeline.datamanager
        self.rays_per_step = datamanager.config.train_num_rays_per_batch
        self.gate, self.lock, self.rate = PauseGate(), ModelLock(), StepRate()
        self.step_duration = MovingAverage()  # seconds a training step holds the model
        self.step = 0 if checkpoint_step is None else checkpoint_step + 1  # steps the model has trained
        self._status_args: Optional[tuple] = None
        self._notice = ""  # the trainer's warning of a run that would take days
        self._status_shown_at = -math.inf
        self._mesh_thread: Optional[threading.Thread] = None
        self._stopped = threading.Event()
        training = checkpoint_step is None
        photo_names = view_names(datamanager.train_dataparser_outputs.image_filenames)
        self.panel = Panel(self.server.gui, photo_names, config.still_resolution, training)
        self._add_scene(datamanager, config)
        self.renderer = RenderThread(self.model, self.lock, RenderInputs(
            chunk_rays=self.rays_per_step, step_seconds=self._step_seconds, moving_resolution=config.moving_resolution,
            refresh_fraction=config.refresh_fraction if training else 0.0, settings=self.panel.settings,
            step=lambda: self.step, report=self._show_render_info,
        ))
        self._connect_panel()
        if not training:
            self.panel.status.content = finished_status(self.step)
        self.server.on_client_connect(self._on_client_connect)
        self.server.on_client_disconnect(lambda client: self.renderer.client_left(client.client_id))
        self.renderer.start()

    def _add_scene(self, datamanager, config: ViewerConfig) -> None:
        radius = float(self.model.scene_box.sphere_radius)
        photos = [image.rgb for image in datamanager.train_images]
        is_gray = datamanager.train_is_gray.tolist()
        add_photo_frustums(self.server, datamanager.train_cameras, photos, is_gray, FRUSTUM_SCALE * radius, move_to_view)
        points = datamanager.train_dataparser_outputs.metadata.get(MetadataKey.DENSE_POINTS)
        if points is not None:
            positions, colors = points.positions.numpy(), points.colors.numpy()
            add_dense_points(self.server, positions, colors, config.max_num_display_points, POINT_SIZE * radius)
        add_scene_sphere(self.server, radius)
        set_start_view(self.server, datamanager.train_cameras)

    def _connect_panel(self) -> None:
        self.panel.on_settings_changed(self.renderer.wake)
        self.panel.mesh_button.on_click(lambda event: self.extract_mesh(int(self.panel.mesh_resolution.value)))
        if self.panel.pause_button is not None:
            self.panel.pause_button.on_click(lambda event: self.resume() if self.gate.paused else self.pause())

    def _on_client_connect(self, client) -> None:
        def camera_moved(camera) -> None:
            if camera.image_height > 0:  # a hidden page has no canvas to render for
                self.renderer.camera_moved(client.client_id, client, ViewState.of(camera))

        client.camera.on_update(camera_moved)

    @property
    def paused(self) -> bool:
        return self.gate.paused

    def pause(self) -> None:
        """Training stops before its next step (the viewer keeps rendering)."""
        self.gate.pause()
        self.panel.show_paused(True)
        self._show_status(force=True)

    def resume(self) -> None:
        self.gate.resume()
        self.panel.show_paused(False)
        self._show_status(force=True)

    @contextlib.contextmanager
    def training_step(self):
        """Wraps one training step: waits while paused, then holds the model for the step."""
        if self.gate.wait():
            self.rate.restart()  # the time paused is no step time
        with self.lock.training_step():
            began = time.perf_counter()
            yield
            self.step_duration.add(time.perf_counter() - began)

    def exclusive_model(self):
        """Keeps the viewer's renders off the model (for the trainer's evaluations, which switch
        it to eval mode and back), without waiting for a pause or counting as a step."""
        return self.lock.training_step()

    def _step_seconds(self) -> Optional[float]:
        """How long a training step holds the model now; None while training does not run."""
        return None if self.gate.paused or self._stopped.is_set() else self.step_duration.value

    def update(self, step: int, max_steps: int, values: Dict[str, float], rays_per_second: float) -> None:
        """After each step (`step` counts from 0): the model changed; the progress text (at most
        every STATUS_PERIOD_S)."""
        self.step = step + 1
        self.rate.tick(time.monotonic())
        if self.rate.seconds_per_step:  # the current rate, not the trainer's average with pauses in it
            rays_per_second = self.rays_per_step / self.rate.seconds_per_step
        self._status_args = (step, max_steps, values, rays_per_second)
        self._show_status(force=step == max_steps - 1)

    def _show_status(self, force: bool) -> None:
        now = time.monotonic()
        if self._status_args is None or not (force or now - self._status_shown_at >= STATUS_PERIOD_S):
            return
        self._status_shown_at = now
        self.panel.status.content = training_status(*self._status_args, self.rate.seconds_per_step, self.gate.paused, self._notice)

    def show_notice(self, text: str) -> None:
        """A line the trainer wants seen (the same it printed), under the progress text from now on."""
        self._notice = text
        self._show_status(force=True)

    def _show_render_info(self, text: str) -> None:
        self.panel.render_info.content = f"Render: {text}"

    def extract_mesh(self, resolution: int) -> threading.Thread:
        """Marching cubes of the current model in a background thread, then shown in the scene."""
        self.panel.mesh_button.disabled = True
        self._mesh_thread = threading.Thread(target=self._mesh_job, args=(resolution,), name="viewer-mesh", daemon=True)
        self._mesh_thread.start()
        return self._mesh_thread

    def _mesh_job(self, resolution: int) -> None:
        info, step = self.panel.mesh_info, self.step
        shown_at = [-math.inf]

        def progress(fraction: float) -> None:
            if time.monotonic() - shown_at[0] >= STATUS_PERIOD_S:
                shown_at[0] = time.monotonic()
                info.content = f"Marching cubes at {resolution}: {fraction:.0%}"

        try:
            mesh = extract_preview_mesh(
                self.model, self.lock, resolution, self.rays_per_step * MESH_POINTS_PER_RAY, progress, self._stopped.is_set
            )
            if mesh is None:
                info.content = "This method has no surface to extract."
            elif len(mesh.faces) == 0:
                info.content = f"No surface yet at step {step}."
            else:
                self.server.scene.add_mesh_trimesh("/mesh", mesh)
                info.content = f"Mesh of step {step} at {resolution}: {len(mesh.vertices):,} vertices, {len(mesh.faces):,} faces"
        except MeshCancelled:
            return
        except Exception:  # the viewer (and training) go on without the mesh
            info.content = "Mesh extraction failed (traceback on stderr)."
            traceback.print_exc(file=sys.stderr)
        finally:
            self.panel.mesh_button.disabled = False

    def stop(self) -> None:
        """Stop rendering and meshing (each ends within one chunk), then the server."""
        self._stopped.set()
        self.gate.resume()
        self.renderer.stop()
        self.renderer.join()
        if self._mesh_thread is not None:
            self._mesh_thread.join()
        self.server.stop()
