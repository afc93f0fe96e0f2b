"""The viewer in headless Chromium, for the end-to-end test and the overhead benchmark: a command
that serves a viewer, its URL, and the page (Playwright driving Debian's chromium)."""

from __future__ import annotations

import os
import queue
import signal
import subprocess
import threading
import time
from pathlib import Path
from typing import Sequence, Tuple

CHROMIUM = Path("/usr/bin/chromium")
BROWSER_ARGS = (
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
)  # software WebGL (SwiftShader), and no outbound connections
URL_PREFIX = "Viewer at "  # what ns-train and ns-viewer print


def start_serving(command: Sequence, cwd: Path, timeout: float = 90.0) -> Tuple[subprocess.Popen, str]:
    """Start `command` (ns-train --vis viewer, ns-viewer) and wait for its viewer: (process, URL)."""
    process = subprocess.Popen(
        [*map(str, command)], cwd=cwd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
        # Ctrl-C must reach it even when this runs in the background, where the shell ignores SIGINT
        # for every process it starts (and children inherit that).
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in process.stdout], daemon=True).start()
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            line = lines.get(timeout=1.0)
        except queue.Empty:
            if process.poll() is not None:
                raise RuntimeError(f"{command[0]} exited with {process.returncode} before serving the viewer")
            continue
        if line.startswith(URL_PREFIX):
            return process, line[len(URL_PREFIX):].split()[0]
    process.kill()
    raise RuntimeError(f"{command[0]} printed no viewer URL in {timeout:.0f} s")


def launch_chromium(playwright):
    return playwright.chromium.launch(executable_path=str(CHROMIUM), args=list(BROWSER_ARGS))


def open_page(browser, url: str, width: int = 800, height: int = 600):
    """The viewer's page, once its 3-D canvas is there."""
    page = browser.new_page(viewport={"width": width, "height": height})
    page.goto(url)
    page.wait_for_selector("canvas", timeout=30000)
    return page
