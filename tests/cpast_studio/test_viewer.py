"""The viewer's logic without a browser: camera conversion, what to render when, render-mode
pictures, the model lock and pause, the progress text, the --vis default."""

import math
import socket
import threading
import time

import numpy as np
import pytest
import torch

from cpast_studio.utils.camera_paths import look_at, pinhole_cameras
from cpast_studio.utils.colors import LUMINANCE_WEIGHTS
from cpast_studio.utils.render_pictures import depth_picture, gray_photo_picture
from cpast_studio.viewer.model_lock import ModelLock, PauseGate, inference_mode
from cpast_studio.viewer.pictures import FAR_DEPTH, RENDER_MODES, composite_depth, to_uint8
from cpast_studio.viewer.render_thread import (
    APPEARANCE_INDEX, ChunkSizer, ClientState, RefreshBudget, RenderSettings, render_outputs, wanted_render,
)
from cpast_studio.viewer.status import StepRate, training_status
from cpast_studio.viewer.view_cameras import ViewState, image_size, photo_view, ray_cosines, rotation_matrix_to_wxyz, view_camera
from cpast_studio.viewer.viewer import free_port


def test_free_port_skips_a_port_in_use():
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen(1)
        port = busy.getsockname()[1]
        assert free_port("127.0.0.1", port) != port


def a_camera(position=(0.3, -2.0, 0.5), width=64, height=48, focal=50.0):
    pose = look_at(torch.tensor([position], dtype=torch.float64), torch.zeros(3, dtype=torch.float64), torch.tensor([0.0, 0.0, 1.0]).double())

    def one(value):
        return torch.tensor([value])
    return pinhole_cameras(pose.float(), one(focal), one(focal), one(width / 2), one(height / 2), one(width), one(height))


def test_rotations_of_half_a_turn_survive_the_quaternion_round_trip():
    half_turn = np.diag([1.0, -1.0, -1.0])  # trace -1: where the naive formula divides by zero
    view = ViewState(tuple(rotation_matrix_to_wxyz(half_turn)), (0.0, 0.0, 0.0), 1.0, 1.0)
    assert np.allclose(view.camera_to_world()[:, :3], half_turn)


def test_a_training_photo_seen_from_the_browser_is_the_same_camera_at_the_chosen_size():
    photo = a_camera()
    camera = view_camera(photo_view(photo, 0), longest_side=32)
    assert (int(camera.width[0]), int(camera.height[0])) == (32, 24)
    assert torch.allclose(camera.camera_to_worlds, photo.camera_to_worlds, atol=1e-6)
    assert float(camera.fy[0]) == pytest.approx(50.0 / 2, rel=1e-5)  # half the size, half the focal length
    rays, photo_rays = camera.rays_for_image(0), photo.rays_for_image(0)
    assert torch.allclose(rays.directions[0], photo_rays.directions[0], atol=0.02)  # the top-left corner, same ray


def test_the_vertical_field_of_view_is_the_browsers():
    view = ViewState((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), fov=math.radians(60), aspect=16 / 9)
    camera = view_camera(view, longest_side=160)
    assert (int(camera.width[0]), int(camera.height[0])) == (160, 90)
    assert math.degrees(2 * math.atan(45 / float(camera.fy[0]))) == pytest.approx(60, abs=1e-4)
    assert image_size(0.5, 100) == (50, 100)


def test_ray_cosines_turn_ray_distance_into_depth_along_the_axis():
    camera = a_camera(width=5, height=5, focal=2.0)
    cosines = ray_cosines(camera)  # [5, 5]
    rays = camera.rays_for_image(0)
    forward = camera.camera_to_worlds[0, :, 2]
    assert torch.allclose(cosines.reshape(-1), rays.directions @ forward, atol=1e-5)


def settled_client(view, settings, step, side):
    from cpast_studio.viewer.render_thread import RenderKey

    return ClientState(handle=None, view=view, moved_at=0.0, shown=RenderKey(view, settings, side, step))


def test_a_moving_camera_renders_small_and_a_stopped_one_refined():
    view, settings = ViewState((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 1.0), RenderSettings(resolution=256)
    client = ClientState(handle=None, view=view, moved_at=100.0)
    assert wanted_render(client, settings, step=5, now=100.1, moving_resolution=64, may_refresh=False).longest_side == 64
    client.shown = wanted_render(client, settings, step=5, now=100.1, moving_resolution=64, may_refresh=False)
    assert wanted_render(client, settings, step=5, now=100.2, moving_resolution=64, may_refresh=False) is None  # still moving, shown
    for side in (128, 256):  # stopped: the picture doubles up to the still resolution
        client.shown = wanted_render(client, settings, step=5, now=101.0, moving_resolution=64, may_refresh=False)
        assert client.shown.longest_side == side
    assert wanted_render(client, settings, step=5, now=101.0, moving_resolution=64, may_refresh=False) is None
    depth = RenderSettings(mode="Depth", resolution=256)  # new settings on a stopped camera: at once
    assert wanted_render(client, depth, step=5, now=101.0, moving_resolution=64, may_refresh=False).longest_side == 256


def test_an_idle_browser_renders_nothing_until_the_model_may_be_refreshed():
    view, settings = ViewState((1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 1.0, 1.0), RenderSettings(resolution=128)
    client = settled_client(view, settings, step=5, side=128)
    assert wanted_render(client, settings, step=5, now=500.0, moving_resolution=64, may_refresh=True) is None
    assert wanted_render(client, settings, step=9, now=500.0, moving_resolution=64, may_refresh=False) is None
    assert wanted_render(client, settings, step=9, now=500.0, moving_resolution=64, may_refresh=True).step == 9
    depth = RenderSettings(mode="Depth", resolution=128)
    assert wanted_render(client, depth, step=5, now=500.0, moving_resolution=64, may_refresh=False).settings == depth


def test_refreshes_take_at_most_their_share_of_the_time():
    budget = RefreshBudget(0.05)
    assert budget.allows(0.0)
    budget.spend(2.0, now=10.0)  # a 2 s render: the next refresh 40 s later
    assert not budget.allows(49.0) and budget.allows(50.0)
    assert not RefreshBudget(0.0).allows(1e9)


def test_render_chunks_take_half_a_training_step():
    step_seconds = [1.0]
    sizer = ChunkSizer(100, lambda: step_seconds[0])
    sizer.record(100, 0.25)  # 400 rays/s: half a step is 200 rays
    assert sizer.rays == 200
    sizer.record(200, 0.01)  # much faster: grows by at most 2x
    assert sizer.rays == 400
    step_seconds[0] = None  # not training: chunks of IDLE_CHUNK_S
    sizer.record(400, 4.0)
    assert sizer.rays == 200  # shrinks by at most 2x


class RecordingModel(torch.nn.Module):
    """Outputs its rays' directions and the appearance metadata; remembers its modes and grad."""

    def __init__(self):
        super().__init__()
        self.calls = []

    def get_outputs_for_camera_ray_bundle(self, rays):
        self.calls.append((len(rays), self.training, torch.is_grad_enabled(), rays.metadata.get(APPEARANCE_INDEX)))
        return {"rgb": rays.directions.abs(), "depth": torch.ones(len(rays), 1)}


def test_render_outputs_chunks_rays_in_eval_mode_and_leaves_training_mode_alone():
    model, camera = RecordingModel(), a_camera(width=8, height=6)
    outputs = render_outputs(model, camera, ChunkSizer(20, lambda: None), ModelLock(), appearance_index=3)
    assert outputs["rgb"].shape == (6, 8, 3) and outputs["depth"].shape == (6, 8, 1)
    assert torch.allclose(outputs["rgb"].reshape(-1, 3), camera.rays_for_image(0).directions.abs())
    assert [count for count, *_ in model.calls][0] == 20 and sum(count for count, *_ in model.calls) == 48
    assert all(not training and not grad for _, training, grad, _ in model.calls)
    assert all(torch.equal(index, torch.full((count,), 3)) for count, _, _, index in model.calls)
    assert model.training  # back as the trainer left it
    assert render_outputs(model, camera, ChunkSizer(20, lambda: None), ModelLock(), abort=lambda: True) is None


def test_gray_photo_mode_is_the_luminance_in_three_channels():
    rgb = torch.tensor([[[1.0, 0.0, 0.0], [0.2, 0.4, 0.6]]])  # [1, 2, 3]
    picture = gray_photo_picture({"rgb": rgb})
    expected = rgb @ torch.tensor(LUMINANCE_WEIGHTS)
    assert torch.allclose(picture, expected[..., None].expand(-1, -1, 3))
    assert set(RENDER_MODES) == {"RGB", "Normal", "Depth", "Gray photo"}


def fake_outputs():
    accumulation = torch.tensor([[[1.0], [1.0], [0.1]]])  # [1, 3, 1]: two surface pixels, one background
    return {
        "rgb": torch.full((1, 3, 3), 0.5), "accumulation": accumulation, "depth": torch.tensor([[[1.0], [3.0], [0.2]]]),
        "normal": torch.tensor([[[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]]),
    }


def test_depth_and_normal_modes_are_colorized():
    outputs = fake_outputs()
    depth = to_uint8(RENDER_MODES["Depth"](outputs))
    assert depth.shape == (1, 3, 3) and depth.dtype == np.uint8
    assert depth[0, 0, 2] > depth[0, 0, 0] and depth[0, 1, 0] > depth[0, 1, 2]  # near blue, far red (turbo)
    assert (depth[0, 2] == 0).all()  # background black
    assert torch.equal(RENDER_MODES["Depth"](outputs), depth_picture(outputs))
    normal = to_uint8(RENDER_MODES["Normal"](outputs))
    assert normal[0, 0].tolist() == [128, 128, 255] and normal[0, 2].tolist() == [128, 0, 128]


def test_composite_depth_is_along_the_axis_and_far_for_the_background():
    depth = composite_depth(fake_outputs(), torch.tensor([[1.0, 0.5, 1.0]]))
    assert depth.tolist() == [[1.0, 1.5, FAR_DEPTH]]


def test_a_training_step_waits_while_paused_and_goes_on_resume():
    gate, lock, done = PauseGate(), ModelLock(), threading.Event()
    gate.pause()

    def training():
        gate.wait()
        with lock.training_step():
            done.set()

    thread = threading.Thread(target=training)
    thread.start()
    assert not done.wait(0.3) and gate.paused
    gate.resume()
    assert done.wait(5.0)
    thread.join()


def test_steps_and_render_chunks_take_turns():
    lock, log, stop = ModelLock(), [], threading.Event()

    def renderer():
        while not stop.is_set():
            with lock.render_chunk():
                log.append("chunk")
                time.sleep(0.002)

    thread = threading.Thread(target=renderer)
    thread.start()
    for _ in range(20):
        with lock.training_step():
            log.append("step")
            time.sleep(0.002)
    stop.set()
    thread.join()
    steps = [index for index, entry in enumerate(log) if entry == "step"]
    assert all(later - earlier <= 2 for earlier, later in zip(steps, steps[1:]))  # at most one chunk between steps
    assert log[steps[0]:steps[-1]].count("chunk") >= 10  # and rendering is not starved


def test_inference_mode_restores_the_training_mode_and_grad():
    model = torch.nn.Linear(2, 2)
    with inference_mode(model, ModelLock()):
        assert not model.training and not torch.is_grad_enabled()
    assert model.training and torch.is_grad_enabled()


def test_the_progress_text_shows_step_rate_losses_and_eta():
    text = training_status(99, 600, {"rgb_loss": 0.0312, "eikonal_loss": 0.002, "inv_s": 40.0, "psnr": 17.25}, 12345.6, 0.5, False)
    assert "**Training**: step 100 / 600" in text and "12,346 rays/s" in text and "ETA 4 min 10 s" in text
    assert "rgb_loss 0.0312" in text and "psnr 17.25" in text and "inv_s" not in text
    assert training_status(99, 600, {}, 1.0, None, True).startswith("**Paused**")
    warned = training_status(99, 600, {}, 1.0, 0.5, False, "at 31 s a step, the steps left take about 36 days")
    assert warned.endswith("**Note**: at 31 s a step, the steps left take about 36 days")


def test_the_step_rate_leaves_out_the_time_paused():
    rate = StepRate()
    for now in (0.0, 1.0, 2.0):
        rate.tick(now)
    rate.restart()  # paused from 2 s to 100 s
    rate.tick(100.0)
    rate.tick(101.0)
    assert rate.seconds_per_step == pytest.approx(1.0)


@pytest.mark.parametrize("terminal, expected", [(True, "viewer"), (False, "none")])
def test_vis_auto_serves_the_viewer_only_from_a_terminal(monkeypatch, tmp_path, terminal, expected):
    import copy
    import sys

    from cpast_studio.scripts.train import prepare_config
    from method_configs import neus_w_fast

    config = copy.deepcopy(neus_w_fast.config)
    config.data = tmp_path
    monkeypatch.setattr(sys.stdout, "isatty", lambda: terminal)
    assert config.vis == "auto" and prepare_config(config).vis == expected


class FakeScene:
    """Records what the viewer adds to a viser scene."""

    def __init__(self):
        self.frustums, self.clicks = [], []

    def add_camera_frustum(self, name, **properties):
        self.frustums.append(properties)
        return self

    def on_click(self, callback):
        self.clicks.append(callback)


class FakeServer:
    def __init__(self):
        self.scene = FakeScene()


def test_gray_photos_get_gray_frustums_and_a_click_moves_the_browser_there():
    cameras = pinhole_cameras(
        torch.cat([a_camera().camera_to_worlds, a_camera(position=(2.0, 0.5, 0.3)).camera_to_worlds]),
        *(torch.tensor([value, value]) for value in (50.0, 50.0, 32.0, 24.0, 64, 48)),
    )
    gray = np.full((48, 64, 3), 90, dtype=np.uint8)
    color = np.zeros((48, 64, 3), dtype=np.uint8)
    color[..., 0] = 200
    server, clicked = FakeServer(), []
    from cpast_studio.viewer.scene import COLOR_FRUSTUM, GRAY_FRUSTUM, THUMBNAIL_SIZE, add_photo_frustums

    add_photo_frustums(server, cameras, [gray, color], [True, False], 0.1, lambda client, view: clicked.append((client, view)))
    gray_frustum, color_frustum = server.scene.frustums
    assert gray_frustum["color"] == GRAY_FRUSTUM and color_frustum["color"] == COLOR_FRUSTUM
    assert (gray_frustum["image"] == 90).all() and color_frustum["image"][..., 0].min() == 200
    assert max(gray_frustum["image"].shape[:2]) <= THUMBNAIL_SIZE
    assert np.allclose(color_frustum["position"], [2.0, 0.5, 0.3]) and color_frustum["aspect"] == pytest.approx(64 / 48)

    class Event:
        client = "browser"

    server.scene.clicks[1](Event())
    assert clicked == [("browser", photo_view(cameras, 1))]


class FakeCamera:
    position = look_at = up_direction = fov = None


class FakeClient:
    def __init__(self):
        self.camera = FakeCamera()

    def atomic(self):
        import contextlib

        return contextlib.nullcontext()


def test_moving_the_browser_to_a_photo_keeps_its_center_direction_and_field_of_view():
    from cpast_studio.viewer.scene import move_to_view

    view, client = photo_view(a_camera(), 0), FakeClient()
    move_to_view(client, view)
    pose = view.camera_to_world()
    assert np.allclose(client.camera.position, pose[:, 3])
    forward = (client.camera.look_at - client.camera.position) / np.linalg.norm(client.camera.look_at - client.camera.position)
    assert np.allclose(forward, pose[:, 2]) and np.allclose(client.camera.up_direction, -pose[:, 1])
    assert np.linalg.norm(client.camera.look_at - client.camera.position) == pytest.approx(np.linalg.norm(pose[:, 3]))
    assert client.camera.fov == view.fov
