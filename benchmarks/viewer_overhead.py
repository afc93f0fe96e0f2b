"""Training speed with the web viewer open in an idle browser, against no viewer (issue 5: at
most 10% slower).

    python benchmarks/viewer_overhead.py                      # neus-w-fast on the demo scene
    python benchmarks/viewer_overhead.py --steps 40 --repeats 3 -- --pipeline.datamanager.train-num-rays-per-batch 256

A repeat trains the same run twice, with --vis none and with --vis viewer and an idle client (in
turns: the first run alternates); steps --skip..--skip + --steps are timed from the
metrics.jsonl lines as they appear, in wall time and in the training process's CPU time.
--client chromium: headless Chromium on the page, its camera left alone; the render that a new
view gets (refined, at --viewer.still-resolution) must be done within --skip steps. Chromium
draws the page with software WebGL on the same cores, which a browser on another machine does
not: --client websocket connects a bare viser client instead (it takes the scene and every
update, and sends no camera). Writes benchmarks/results/viewer_overhead_<client>.md.

On a machine that other programs share, run it with OMP_WAIT_POLICY=PASSIVE: spinning OpenMP
threads otherwise make the run without the viewer several times slower (libgomp spins less once a
second thread, the viewer's renderer, has used torch).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Iterator, List, Sequence, Tuple

from cpast_studio.viewer.headless import launch_chromium, open_page, start_serving
from cpast_studio.viewer.viewer import free_port

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
RUN_FLAGS = (
    "--max-num-iterations", 100000, "--mesh-resolution", 0, "--steps-per-log", 1, "--steps-per-save", 100000,
    "--steps-per-eval-batch", 0, "--machine.device-type", "cpu",
)  # killed once timed


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, all its threads (Linux /proc)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class StepClock:
    """When each line of a run's metrics.jsonl appeared, and the run's CPU time then (polled
    every 20 ms). Wall time is what a user waits; CPU time per step is what the viewer adds
    even when other programs share the machine."""

    def __init__(self, metrics: Path, pid: int) -> None:
        self.metrics, self.pid, self.times, self.cpu, self._stop = metrics, pid, [], [], threading.Event()
        threading.Thread(target=self._poll, daemon=True).start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            count = len(self.metrics.read_text().splitlines()) if self.metrics.exists() else 0
            if count > len(self.times):
                now, cpu = time.monotonic(), cpu_seconds(self.pid)
                self.times.extend([now] * (count - len(self.times)))
                self.cpu.extend([cpu] * (count - len(self.cpu)))
            time.sleep(0.02)

    def rates(self, first: int, count: int, timeout: float = 3600.0) -> Tuple[float, float]:
        """(steps per second, CPU seconds per step) over steps first..first + count."""
        deadline = time.monotonic() + timeout
        while len(self.times) <= first + count:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.metrics}: step {first + count} not reached in {timeout:.0f} s")
            time.sleep(0.1)
        self._stop.set()
        last = first + count
        return count / (self.times[last] - self.times[first]), (self.cpu[last] - self.cpu[first]) / count


def train_command(output: Path, vis: str, data: Path, extra: Sequence[str]) -> List:
    return [
        Path(sys.executable).parent / "ns-train", "neus-w-fast", "--data", data, "--output-dir", output,
        "--experiment-name", "bench", "--timestamp", vis, "--vis", vis, "--viewer.websocket-port", free_port("127.0.0.1", 7800),
        *RUN_FLAGS, *extra,
    ]


def still_resolution(extra: Sequence[str]) -> int:
    """The longest side of a stopped camera's render in this run."""
    from cpast_studio.configs.base_config import ViewerConfig

    flags = [str(flag) for flag in extra]
    flag = "--viewer.still-resolution"
    return int(flags[flags.index(flag) + 1]) if flag in flags else ViewerConfig().still_resolution


@contextlib.contextmanager
def chromium_on_page(playwright, url: str, clock: StepClock, skip: int, extra: Sequence[str]) -> Iterator[None]:
    """Headless Chromium on the page, once the render of its view is there (landscape: the
    render's width is the still resolution)."""
    browser = launch_chromium(playwright)
    try:
        open_page(browser, url).get_by_text(f"Render: RGB, {still_resolution(extra)} x").wait_for(timeout=3600000)
        if len(clock.times) >= skip:
            raise RuntimeError(f"the first render arrived after step {len(clock.times)}: raise --skip")
        yield
    finally:
        browser.close()


@contextlib.contextmanager
def websocket_client(url: str) -> Iterator[None]:
    """A bare viser client: it takes the scene and every update and sends nothing (no camera, so
    no render): what the viewer costs training with a browser elsewhere, its page drawn."""
    import asyncio

    import viser
    import websockets

    stop = threading.Event()

    async def listen() -> None:
        address = url.replace("http://", "ws://", 1)
        async with websockets.connect(address, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as socket:
            while not stop.is_set():
                try:
                    await asyncio.wait_for(socket.recv(), 0.5)
                except asyncio.TimeoutError:
                    pass

    thread = threading.Thread(target=lambda: asyncio.run(listen()), daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join(10)


def with_viewer(playwright, client: str, output: Path, data: Path, skip: int, steps: int, extra: Sequence[str]) -> Tuple[float, float]:
    """(steps/s, CPU s/step) over steps skip..skip + steps with an idle client on the viewer."""
    process, url = start_serving(train_command(output, "viewer", data, extra), cwd=REPO)
    try:
        clock = StepClock(output / "bench" / "neus-w-fast" / "viewer" / "metrics.jsonl", process.pid)
        connected = chromium_on_page(playwright, url, clock, skip, extra) if client == "chromium" else websocket_client(url)
        with connected:
            return clock.rates(skip, steps)
    finally:
        process.kill()


def without_viewer(output: Path, data: Path, skip: int, steps: int, extra: Sequence[str]) -> Tuple[float, float]:
    command = train_command(output, "none", data, extra)
    process = subprocess.Popen([*map(str, command)], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return StepClock(output / "bench" / "neus-w-fast" / "none" / "metrics.jsonl", process.pid).rates(skip, steps)
    finally:
        process.kill()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=60, help="steps timed per run")
    parser.add_argument("--skip", type=int, default=15, help="steps before the timing (the browser's first render must be done)")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--client", choices=("chromium", "websocket"), default="chromium", help="who connects (see the docstring)")
    parser.add_argument("--data", type=Path, default=REPO / "examples" / "theater")
    parser.add_argument("extra", nargs="*", help="more ns-train flags, after --")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    rows = []
    with sync_playwright() as playwright:
        for repeat in range(args.repeats):
            output = Path(tempfile.mkdtemp(prefix="viewer_overhead_"))
            try:
                def viewer():
                    return with_viewer(playwright, args.client, output, args.data, args.skip, args.steps, args.extra)

                def plain():
                    return without_viewer(output, args.data, args.skip, args.steps, args.extra)

                if repeat % 2:  # alternate the order: a machine that speeds up or slows down favors neither
                    viewer_rate, plain_rate = viewer(), plain()
                else:
                    plain_rate, viewer_rate = plain(), viewer()
            finally:
                shutil.rmtree(output, ignore_errors=True)
            rows.append((repeat, plain_rate, viewer_rate))
            print(f"repeat {repeat}: without the viewer {describe(plain_rate)}, with an idle {args.client} {describe(viewer_rate)}", flush=True)
    write_results(rows, args)


def describe(rate: Tuple[float, float]) -> str:
    return f"{rate[0]:.3f} steps/s, {rate[1]:.3f} CPU s/step"


def change(viewer: float, plain: float) -> str:
    return f"{viewer / plain - 1:+.1%}"


def write_results(rows, args) -> None:
    extra = f" -- {' '.join(args.extra)}" if args.extra else ""
    policy = f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']} " if "OMP_WAIT_POLICY" in os.environ else ""
    lines = [
        "# Training speed with an idle browser on the viewer", "",
        f"`{policy}python benchmarks/viewer_overhead.py --steps {args.steps} --skip {args.skip} --repeats {args.repeats} --client {args.client}{extra}`",
        f"(neus-w-fast on the demo scene, CPU): steps {args.skip}..{args.skip + args.steps} of a run without the viewer and of",
        f"one with it and an idle {args.client} client.", "",
        "| repeat | steps/s, no viewer | steps/s, idle client | change | CPU s/step, no viewer | CPU s/step, idle client | change |",
        "|---|---|---|---|---|---|---|",
    ]
    for repeat, plain, viewer in rows:
        lines.append(
            f"| {repeat} | {plain[0]:.3f} | {viewer[0]:.3f} | {change(viewer[0], plain[0])} "
            f"| {plain[1]:.3f} | {viewer[1]:.3f} | {change(viewer[1], plain[1])} |"
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"viewer_overhead_{args.client}.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
