"""The model rendered from each browser's camera, in a background thread: small while the camera
moves, refined in steps when it stops, again as the model trains on (within a time budget; at
once when training pauses)."""

from __future__ import annotations

import math
import sys
import threading
import time
import traceback
from dataclasses import dataclass, field
from typing import Callable, Dict, List, Optional

import torch
from torch import Tensor

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.cameras.rays import APPEARANCE_INDEX
from cpast_studio.viewer.model_lock import ModelLock, inference_mode
from cpast_studio.viewer.pictures import RENDER_MODES, composite_depth, to_uint8
from cpast_studio.viewer.view_cameras import ViewState, image_size, ray_cosines, view_camera

STILL_AFTER_S = 0.3  # a camera unchanged this long has stopped: render it refined
POLL_S = 0.1  # how often the thread looks for work without being woken
CHUNK_SHARE_OF_STEP = 0.5  # a render chunk takes about this share of a training step
IDLE_CHUNK_S = 0.2  # a chunk's duration while nothing trains (how soon a render gives way)
MIN_CHUNK_RAYS, MAX_CHUNK_RAYS = 16, 1 << 16


@dataclass(frozen=True)
class RenderSettings:
    """What the panel asks for."""

    mode: str = "RGB"  # a key of RENDER_MODES
    appearance_index: Optional[int] = None  # None: the average appearance
    resolution: int = 256  # longest side, pixels, of a still camera's render


@dataclass(frozen=True)
class RenderKey:
    """What a render shows: comparing keys tells whether a browser needs a new one."""

    view: ViewState
    settings: RenderSettings
    longest_side: int
    step: int


@dataclass
class ClientState:
    handle: object  # viser ClientHandle
    view: Optional[ViewState] = None  # the browser's latest camera
    moved_at: float = -math.inf  # time.monotonic() of its latest change
    shown: Optional[RenderKey] = None  # what its background shows


def wanted_render(
    client: ClientState, settings: RenderSettings, step: int, now: float, moving_resolution: int, may_refresh: bool
) -> Optional[RenderKey]:
    """The render a browser needs now, or None: a new view, new settings or a stopped camera
    always render; a newer model (`step`: steps trained) only when `may_refresh`. A stopped
    camera's picture doubles in size from the moving one's up to the still resolution: each
    step costs a quarter of the next, and a CPU shows a sharper picture well before the last."""
    if client.view is None:
        return None
    shown = client.shown
    refining = shown is not None and (shown.view, shown.settings) == (client.view, settings)
    if now - client.moved_at < STILL_AFTER_S:  # moving
        side = min(moving_resolution, settings.resolution)
    elif refining and shown.longest_side < settings.resolution:
        side = min(settings.resolution, 2 * shown.longest_side)
    else:
        side = settings.resolution
    wanted = RenderKey(client.view, settings, side, step)
    if shown is None or (shown.view, shown.settings, shown.longest_side) != (wanted.view, wanted.settings, wanted.longest_side):
        return wanted
    return wanted if shown.step != step and may_refresh else None


class RefreshBudget:
    """Renders of an unchanged view (the model trained on) take at most `fraction` of the time:
    after a render of s seconds, the next such render waits s / fraction seconds."""

    def __init__(self, fraction: float) -> None:
        self.fraction = fraction
        self._next = -math.inf

    def allows(self, now: float) -> bool:
        return self.fraction > 0 and now >= self._next

    def spend(self, seconds: float, now: float) -> None:
        if self.fraction > 0:
            self._next = now + seconds / self.fraction


class ChunkSizer:
    """Rays per render chunk, sized from measured times so that a chunk takes half a training
    step (a step then waits for less than one step), or IDLE_CHUNK_S while nothing trains."""

    def __init__(self, initial_rays: int, step_seconds: Callable[[], Optional[float]]) -> None:
        self.rays = initial_rays
        self.step_seconds = step_seconds  # a training step's duration now; None: not training

    def record(self, rays: int, seconds: float) -> None:
        """A chunk of `rays` took `seconds`: size the next one (at most twice or half this one)."""
        step_seconds = self.step_seconds()
        target = IDLE_CHUNK_S if step_seconds is None else CHUNK_SHARE_OF_STEP * step_seconds
        wanted = rays * target / max(seconds, 1e-6)
        self.rays = int(min(MAX_CHUNK_RAYS, max(MIN_CHUNK_RAYS, rays / 2, min(wanted, rays * 2))))


def render_outputs(
    model, cameras: Cameras, sizer: ChunkSizer, lock: ModelLock, appearance_index: Optional[int] = None,
    abort: Callable[[], bool] = lambda: False,
) -> Optional[Dict[str, Tensor]]:
    """The model's outputs [h, w, c] for the one camera of `cameras`, in chunks between training
    steps; None when `abort` says so between chunks."""
    height, width = int(cameras.height[0]), int(cameras.width[0])
    rays = cameras.rays_for_image(0)
    if appearance_index is not None:
        rays.metadata[APPEARANCE_INDEX] = torch.full((len(rays),), appearance_index, dtype=torch.long)
    chunks: Dict[str, List[Tensor]] = {}
    start = 0
    while start < len(rays):
        if abort():
            return None
        chunk = rays[start : start + sizer.rays]
        with inference_mode(model, lock):
            began = time.perf_counter()
            outputs = model.get_outputs_for_camera_ray_bundle(chunk)
            sizer.record(len(chunk), time.perf_counter() - began)
        for name, value in outputs.items():
            chunks.setdefault(name, []).append(value.cpu())
        start += len(chunk)
    return {name: torch.cat(values).reshape(height, width, -1) for name, values in chunks.items()}


@dataclass
class RenderInputs:
    chunk_rays: int  # rays of the first chunk (ChunkSizer sizes the next ones)
    step_seconds: Callable[[], Optional[float]]  # a training step's duration now; None: not training
    moving_resolution: int  # longest side while the camera moves
    refresh_fraction: float  # RefreshBudget's fraction
    settings: Callable[[], RenderSettings]  # the panel's current settings
    step: Callable[[], int]  # steps the model has trained
    report: Callable[[str], None] = field(default=lambda text: None)  # one line about the last render


class RenderThread(threading.Thread):
    """Serves every connected browser: call `camera_moved` from viser's camera callbacks and
    `wake` when the settings change."""

    def __init__(self, model, lock: ModelLock, inputs: RenderInputs) -> None:
        super().__init__(name="viewer-render", daemon=True)
        self.model, self.lock, self.inputs = model, lock, inputs
        self.budget = RefreshBudget(inputs.refresh_fraction)
        self.sizer = ChunkSizer(inputs.chunk_rays, inputs.step_seconds)
        self.clients: Dict[int, ClientState] = {}
        self._clients_lock = threading.Lock()
        self._wake = threading.Event()
        self._stopped = threading.Event()

    def camera_moved(self, client_id: int, handle, view: ViewState) -> None:
        with self._clients_lock:
            client = self.clients.setdefault(client_id, ClientState(handle))
            if client.view != view:
                client.view, client.moved_at = view, time.monotonic()
        self._wake.set()

    def client_left(self, client_id: int) -> None:
        with self._clients_lock:
            self.clients.pop(client_id, None)

    def wake(self) -> None:
        self._wake.set()

    def stop(self) -> None:
        self._stopped.set()
        self._wake.set()

    def run(self) -> None:
        while not self._stopped.is_set():
            self._wake.clear()
            job = self._next_job()
            if job is None:
                self._wake.wait(POLL_S)
                continue
            try:
                self._render(*job)
            except Exception:  # a failed render must not end the viewer (nor training)
                job[0].shown = job[1]
                self.inputs.report("render failed (traceback on stderr)")
                traceback.print_exc(file=sys.stderr)

    def _next_job(self):
        settings, step, now = self.inputs.settings(), self.inputs.step(), time.monotonic()
        may_refresh = self.budget.allows(now) or self.inputs.step_seconds() is None  # free while nothing trains
        with self._clients_lock:
            clients = list(self.clients.values())
        for client in clients:
            key = wanted_render(client, settings, step, now, self.inputs.moving_resolution, may_refresh)
            if key is not None:
                return client, key
        return None

    def _render(self, client: ClientState, key: RenderKey) -> None:
        cameras = view_camera(key.view, key.longest_side)
        refined = key.longest_side > self.inputs.moving_resolution

        def outdated() -> bool:  # a refined render gives way to a moving camera or new settings
            changed = client.view != key.view or self.inputs.settings() != key.settings
            return self._stopped.is_set() or (refined and changed)

        started = time.monotonic()
        outputs = render_outputs(self.model, cameras, self.sizer, self.lock, key.settings.appearance_index, outdated)
        if outputs is None or self._stopped.is_set():
            return
        picture = to_uint8(RENDER_MODES[key.settings.mode](outputs))
        depth = composite_depth(outputs, ray_cosines(cameras))
        client.handle.scene.set_background_image(picture, format="jpeg", jpeg_quality=90, depth=depth)
        client.shown = key
        seconds = time.monotonic() - started
        self.budget.spend(seconds, time.monotonic())
        width, height = image_size(key.view.aspect, key.longest_side)
        self.inputs.report(f"{key.settings.mode}, {width} x {height} px, step {key.step}, {seconds:.1f} s")
