"""The Viewer on a real (tiny, untrained) pipeline of the demo scene, without a browser: the page
is served, training steps pause, the render thread answers a camera, the mesh button meshes."""

import copy
import queue
import threading
import urllib.request
from pathlib import Path

import cv2  # noqa: F401  (before anything imports pycolmap)
import numpy as np
import pytest
import torch

from cpast_studio.configs.base_config import ViewerConfig
from cpast_studio.viewer.panel import PAUSE_LABEL, RESUME_LABEL
from cpast_studio.viewer.view_cameras import photo_view
from cpast_studio.viewer.viewer import Viewer, free_port
from method_configs import neus_w_fast

DEMO = Path(__file__).resolve().parents[2] / "examples" / "theater"


def tiny_pipeline():
    config = copy.deepcopy(neus_w_fast.config.pipeline)
    config.datamanager.dataparser.data = DEMO
    config.datamanager.dataparser.max_image_size = 48
    config.datamanager.train_num_rays_per_batch = 64
    model = config.model
    model.num_samples, model.num_importance, model.num_upsample_steps, model.num_background_samples = 16, 8, 1, 4
    model.sdf_field.hash_log2_size = 12
    return config.setup(device=torch.device("cpu"), seed=0, load_eval=False)


@pytest.fixture(scope="module")
def pipeline():
    return tiny_pipeline()


@pytest.fixture(scope="module")
def viewer(pipeline):
    config = ViewerConfig(websocket_port=free_port("127.0.0.1", 7600), moving_resolution=16, still_resolution=32)
    viewer = Viewer(config, pipeline)
    yield viewer
    viewer.stop()


def test_the_page_is_served_at_the_printed_url(viewer):
    with urllib.request.urlopen(viewer.url, timeout=10) as response:
        assert response.status == 200 and b"<html" in response.read().lower()


def test_the_trainers_warning_shows_under_the_progress(pipeline):
    viewer = Viewer(ViewerConfig(websocket_port=free_port("127.0.0.1", 7650)), pipeline)
    try:
        viewer.update(3, 100_000, {"rgb_loss": 0.05}, 64.0)
        viewer.show_notice("at 31 s a step on this cpu, the 99,996 steps left take about 36 days")
        status = viewer.panel.status.content
    finally:
        viewer.stop()
    assert "step 4 / 100000" in status and status.endswith("**Note**: at 31 s a step on this cpu, the 99,996 steps left take about 36 days")


def test_pausing_holds_the_next_training_step_until_resume(viewer):
    entered = threading.Event()

    def step():
        with viewer.training_step():
            entered.set()

    viewer.pause()
    assert viewer.panel.pause_button.label == RESUME_LABEL
    thread = threading.Thread(target=step)
    thread.start()
    assert not entered.wait(0.5)
    viewer.resume()
    assert entered.wait(5.0) and viewer.panel.pause_button.label == PAUSE_LABEL
    thread.join()


def test_the_trainers_evaluations_keep_renders_off_the_model_even_while_paused(viewer):
    rendered = threading.Event()

    def render_chunk():
        with viewer.lock.render_chunk():
            rendered.set()

    viewer.pause()
    try:
        with viewer.exclusive_model():  # does not wait for resume
            thread = threading.Thread(target=render_chunk)
            thread.start()
            assert not rendered.wait(0.3)
    finally:
        viewer.resume()
    assert rendered.wait(5.0)
    thread.join()


class FakeClient:
    """What the render thread needs of a viser client: its scene's background image."""

    def __init__(self):
        self.backgrounds = queue.Queue()
        self.scene = self

    def set_background_image(self, image, format, jpeg_quality, depth):
        self.backgrounds.put((image, depth))


def test_a_browser_camera_gets_a_small_render_then_a_refined_one(viewer, pipeline):
    client = FakeClient()
    viewer.renderer.camera_moved(client_id=1, handle=client, view=photo_view(pipeline.datamanager.train_cameras, 0))
    small, small_depth = client.backgrounds.get(timeout=60)
    refined, _ = client.backgrounds.get(timeout=60)
    viewer.renderer.client_left(1)
    assert small.shape == (11, 16, 3) and refined.shape == (21, 32, 3) and refined.dtype == np.uint8
    assert small_depth.shape == small.shape[:2] and small_depth.dtype == np.float32
    assert viewer.panel.render_info.content.startswith("Render: RGB, 32 x 21 px")
    assert viewer.model.training  # as the trainer left it


def test_the_mesh_button_shows_a_colored_mesh_of_the_model(viewer):
    viewer.extract_mesh(resolution=32).join(timeout=120)
    assert viewer.panel.mesh_info.content.startswith("Mesh of step 0 at 32: ")
    assert not viewer.panel.mesh_button.disabled
