"""End to end: ns-train with the viewer, the page in headless Chromium, pause / resume from the
page, the model's render on screen and another render mode; then ns-viewer on the finished run."""

import signal
import sys
import time
from pathlib import Path

import cv2  # before anything imports pycolmap
import numpy as np
import pytest

from cpast_studio.testing.headless_browser import CHROMIUM, launch_chromium, open_page, start_serving
from cpast_studio.viewer.viewer import free_port

REPO = Path(__file__).resolve().parents[2]
DEMO = REPO / "examples" / "theater"
STEPS = 600  # about 45 s on 2 cores beside the browser: the pause lands long before the end, even on a slow start
FAST_RUN_FLAGS = (
    "--max-num-iterations", STEPS, "--mesh-resolution", 0, "--machine.device-type", "cpu", "--steps-per-log", 1,
    "--steps-per-eval-batch", 0, "--pipeline.datamanager.train-num-rays-per-batch", 64,
    "--pipeline.datamanager.dataparser.max-image-size", 48, "--pipeline.model.sdf-field.hash-log2-size", 12,
    "--pipeline.model.num-samples", 16, "--pipeline.model.num-importance", 8,
    "--pipeline.model.num-upsample-steps", 1, "--pipeline.model.num-background-samples", 4,
    "--viewer.moving-resolution", 32, "--viewer.still-resolution", 64,
)

pytestmark = [
    pytest.mark.slow,  # trains beside a browser: not in the fast subset (docs/dependencies.md)
    pytest.mark.skipif(not CHROMIUM.exists(), reason=f"needs Debian's chromium at {CHROMIUM} (.ci/run installs it)"),
]


def logged_steps(run_dir):
    path = run_dir / "metrics.jsonl"
    return len(path.read_text().splitlines()) if path.exists() else 0


def settled_steps(run_dir, timeout=30.0):
    """The logged step count once it stays the same for a second."""
    deadline, count = time.monotonic() + timeout, -1
    while time.monotonic() < deadline:
        previous, count = count, logged_steps(run_dir)
        if count == previous:
            return count
        time.sleep(1.0)
    raise AssertionError(f"training went on logging steps for {timeout} s after the pause")


def assert_not_blank(page, path):
    page.screenshot(path=str(path))
    picture = cv2.imread(str(path))
    assert picture is not None and picture.std() > 20, f"{path} looks blank"
    assert len(np.unique(picture.reshape(-1, 3), axis=0)) > 200, f"{path} has almost one color"


def test_train_with_the_viewer_pause_from_the_page_and_view_the_finished_run(tmp_path):
    from playwright.sync_api import sync_playwright

    run_dir = tmp_path / "t" / "neus-w-fast" / "r"
    with sync_playwright() as playwright:
        browser = launch_chromium(playwright)
        training, url = start_serving([
            Path(sys.executable).parent / "ns-train", "neus-w-fast", "--data", DEMO, "--output-dir", tmp_path,
            "--experiment-name", "t", "--timestamp", "r", "--vis", "viewer",
            "--viewer.websocket-port", free_port("127.0.0.1", 7700), *FAST_RUN_FLAGS,
        ], cwd=REPO)
        try:
            page = open_page(browser, url)
            page.get_by_text("Training: step").wait_for(timeout=60000)  # the panel is connected
            assert training.poll() is None, f"training ended after {logged_steps(run_dir)} steps, before the page could pause it"
            page.get_by_role("button", name="Pause training").click()
            page.get_by_role("button", name="Resume training").wait_for(timeout=60000)
            page.get_by_text("Paused").wait_for(timeout=30000)
            paused_at = settled_steps(run_dir)  # once the step in flight is logged
            time.sleep(2.0)
            assert logged_steps(run_dir) == paused_at < STEPS and training.poll() is None
            page.get_by_text(f"Render: RGB, 64 x 48 px, step {paused_at},").wait_for(timeout=60000)  # the paused model
            assert_not_blank(page, tmp_path / "training.png")
            page.get_by_role("combobox", name="Mode").click()
            page.get_by_role("option", name="Gray photo").click()
            page.get_by_text("Render: Gray photo, 64 x 48 px").wait_for(timeout=60000)
            page.get_by_role("button", name="Resume training").click()
            assert training.wait(timeout=300) == 0
            assert logged_steps(run_dir) == STEPS
        finally:
            training.kill()
        viewing, url = start_serving([
            Path(sys.executable).parent / "ns-viewer", "--load-config", run_dir / "config.yml",
            "--viewer.websocket-port", free_port("127.0.0.1", 7700), "--viewer.still-resolution", 64,
        ], cwd=REPO)
        try:
            page = open_page(browser, url)
            page.get_by_text(f"Finished run: {STEPS} steps trained").wait_for(timeout=60000)
            page.get_by_text(f"Render: RGB, 64 x 48 px, step {STEPS},").wait_for(timeout=60000)
            assert page.get_by_role("button", name="Pause training").count() == 0
            assert_not_blank(page, tmp_path / "finished.png")
            viewing.send_signal(signal.SIGINT)
            assert viewing.wait(timeout=30) == 130
        finally:
            viewing.kill()
        browser.close()
