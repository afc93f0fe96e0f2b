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
not do; the table gives Chromium's CPU time per training step. --client websocket: a bare viser
client, as a browser on another machine: it takes the scene and every update and sends one camera
(the first photo's view), which the viewer renders, then renders again as the model trains
(within --viewer.refresh-fraction of the time); the table lists the renders it received up to
the end of the timed steps. The table gives each repeat and the median. Writes
benchmarks/results/viewer_overhead_<client>.md.

On a machine that other programs share, run it with OMP_WAIT_POLICY=PASSIVE: spinning OpenMP
threads otherwise make the run without the viewer several times slower (libgomp spins less once a
second thread, the viewer's renderer, has used torch).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Callable, Iterator, List, Sequence, Tuple

from cpast_studio.testing.headless_browser import launch_chromium, open_page, start_serving
from cpast_studio.viewer.viewer import free_port

REPO = Path(__file__).resolve().parents[1]
RESULTS = REPO / "benchmarks" / "results"
RUN_FLAGS = (
    "--max-num-iterations", 100000, "--mesh-resolution", 0, "--steps-per-log", 1, "--steps-per-save", 100000,
    "--steps-per-eval-batch", 0, "--machine.device-type", "cpu",
)  # killed once timed


def process_stat(pid: int) -> Tuple[str, List[str]]:
    """(name, the fields after it) of /proc/<pid>/stat: fields[1] is the parent, [11:15] the CPU
    ticks of the process and of its exited children (user, system)."""
    name, fields = Path(f"/proc/{pid}/stat").read_text().split(" (", 1)[1].rsplit(")", 1)
    return name, fields.split()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process, all its threads (Linux /proc)."""
    fields = process_stat(pid)[1]
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def chromium_cpu_seconds() -> float:
    """CPU time of this benchmark's Chromium processes, their exited children included."""
    total = 0.0
    for stat in Path("/proc").glob("[0-9]*/stat"):
        with contextlib.suppress(OSError):  # a process that ended meanwhile
            pid = int(stat.parent.name)
            name, fields = process_stat(pid)
            if "chrom" in name and _descends_from(pid, os.getpid()):
                total += sum(int(value) for value in fields[11:15])
    return total / os.sysconf("SC_CLK_TCK")


def _descends_from(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        pid = int(process_stat(pid)[1][1])
    return False


class StepClock:
    """When each line of a run's metrics.jsonl appeared, the run's CPU time then, and the
    client's (polled every 20 ms). Wall time is what a user waits; CPU time per step is what the
    viewer adds even when other programs share the machine."""

    def __init__(self, metrics: Path, pid: int, client_cpu: Callable[[], float] = lambda: 0.0) -> None:
        self.metrics, self.pid, self.client_cpu = metrics, pid, client_cpu
        self.samples: List[Tuple[float, float, float]] = []  # per line: (time, run's CPU s, client's CPU s)
        self._stop = threading.Event()
        threading.Thread(target=self._poll, daemon=True).start()

    def _poll(self) -> None:
        while not self._stop.is_set():
            count = len(self.metrics.read_text().splitlines()) if self.metrics.exists() else 0
            if count > len(self.samples):
                sample = (time.monotonic(), cpu_seconds(self.pid), self.client_cpu())
                self.samples.extend([sample] * (count - len(self.samples)))
            time.sleep(0.02)

    def rates(self, first: int, count: int, timeout: float = 3600.0) -> Tuple[float, float, float]:
        """(steps per second, the run's and the client's CPU seconds per step) over steps
        first..first + count."""
        deadline = time.monotonic() + timeout
        while len(self.samples) <= first + count:
            if time.monotonic() > deadline:
                raise RuntimeError(f"{self.metrics}: step {first + count} not reached in {timeout:.0f} s")
            time.sleep(0.1)
        self._stop.set()
        (began, run_began, client_began), (ended, run_ended, client_ended) = self.samples[first], self.samples[first + count]
        return count / (ended - began), (run_ended - run_began) / count, (client_ended - client_began) / count


def metrics_file(output: Path, vis: str) -> Path:
    """The metrics.jsonl of the run that train_command(output, vis, ...) starts."""
    return output / "bench" / "neus-w-fast" / vis / "metrics.jsonl"


def train_command(output: Path, vis: str, data: Path, extra: Sequence[str]) -> List:
    return [
        Path(sys.executable).parent / "ns-train", "neus-w-fast", "--data", data, "--output-dir", output,
        "--experiment-name", "bench", "--timestamp", vis, "--vis", vis, "--viewer.websocket-port", free_port("127.0.0.1", 7800),
        *RUN_FLAGS, *extra,
    ]


def viewer_setting(extra: Sequence[str], name: str):
    """A ViewerConfig field in this run: its --viewer.<name> flag among `extra`, or the default."""
    from cpast_studio.configs.base_config import ViewerConfig

    default = getattr(ViewerConfig(), name)
    flags, flag = [str(flag) for flag in extra], f"--viewer.{name.replace('_', '-')}"
    return type(default)(flags[flags.index(flag) + 1]) if flag in flags else default


@contextlib.contextmanager
def chromium_on_page(playwright, url: str, clock: StepClock, skip: int, extra: Sequence[str]) -> Iterator[None]:
    """Headless Chromium on the page, once the render of its view is there (landscape: the
    render's width is the still resolution)."""
    browser = launch_chromium(playwright)
    try:
        open_page(browser, url).get_by_text(f"Render: RGB, {viewer_setting(extra, 'still_resolution')} x").wait_for(timeout=3600000)
        if len(clock.samples) >= skip:
            raise RuntimeError(f"the first render arrived after step {len(clock.samples)}: raise --skip")
        yield
    finally:
        browser.close()


def first_photo_camera(data: Path, width: int = 800) -> dict:
    """viser's camera message for a canvas `width` pixels wide showing the first training photo's
    view, in the viewer's frame (neus-w-fast's dataparser normalizes the scene)."""

    import cv2  # noqa: F401  (before pycolmap: PNG writes otherwise break)
    from cpast_studio.plugins.registry import discover_methods
    from cpast_studio.viewer.view_cameras import photo_view

    dataparser = discover_methods()["neus-w-fast"].config.pipeline.datamanager.dataparser
    dataparser.data = data
    view = photo_view(dataparser.setup().get_dataparser_outputs("train").cameras, 0)
    look_at, up = view.look_at_and_up(1.0)
    floats = lambda values: [float(value) for value in values]  # noqa: E731  (msgpack takes no numpy scalars)
    return {
        "type": "ViewerCameraMessage", "wxyz": floats(view.wxyz), "position": floats(view.position), "fov": view.fov,
        "near": 0.01, "far": 1000.0, "image_width": width, "image_height": round(width / view.aspect),
        "look_at": floats(look_at), "up_direction": floats(up),
    }


def render_reports(frame: bytes) -> List[str]:
    """The viewer's "Render: ..." lines (one per finished render: size, step, seconds) in one
    frame that viser sends (see viser.infra's _message_producer: two lengths, zstd-compressed
    msgpack, then raw buffers)."""
    import msgspec
    import zstandard

    size, compressed = int.from_bytes(frame[:8], "little"), int.from_bytes(frame[8:16], "little")
    payload = zstandard.ZstdDecompressor().decompress(frame[16 : 16 + compressed], max_output_size=size)
    texts = [message.get("updates", {}).get("_markdown", "") for message in msgspec.msgpack.decode(payload)["messages"]
             if message["type"] == "GuiUpdateMessage"]
    return [text for text in texts if text.startswith("Render: ")]


@contextlib.contextmanager
def websocket_client(url: str, camera: dict) -> Iterator[List[Tuple[float, str]]]:
    """A bare viser client, as a browser elsewhere: it takes the scene and every update and sends
    one camera. Yields the renders' reports as they arrive: (time.monotonic(), "Render: ...")."""
    import asyncio

    import msgspec
    import viser
    import websockets

    stop, renders, failures = threading.Event(), [], []

    async def listen() -> None:
        address = url.replace("http://", "ws://", 1)
        async with websockets.connect(address, subprotocols=[f"viser-v{viser.__version__}"], max_size=None) as socket:
            await socket.send(msgspec.msgpack.encode(camera))
            while not stop.is_set():
                try:
                    frame = await asyncio.wait_for(socket.recv(), 0.5)
                except asyncio.TimeoutError:
                    continue
                renders.extend((time.monotonic(), report) for report in render_reports(frame))

    def run() -> None:
        try:
            asyncio.run(listen())
        except Exception as error:  # the timing must not go on without a client
            failures.append(error)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    try:
        yield renders
    finally:
        stop.set()
        thread.join(10)
    if failures:
        raise RuntimeError(f"the websocket client failed: {failures[0]!r}")


Rates = Tuple[float, float, float, List[str]]  # steps/s, the run's and the client's CPU s/step, renders finished while timed


def with_viewer(playwright, client: str, output: Path, data: Path, skip: int, steps: int, extra: Sequence[str]) -> Rates:
    """Rates over steps skip..skip + steps with an idle client on the viewer."""
    process, url = start_serving(train_command(output, "viewer", data, extra), cwd=REPO)
    try:
        if client == "chromium":
            clock = StepClock(metrics_file(output, "viewer"), process.pid, chromium_cpu_seconds)
            with chromium_on_page(playwright, url, clock, skip, extra):
                return (*clock.rates(skip, steps), [])  # renders: not followed in the page
        clock = StepClock(metrics_file(output, "viewer"), process.pid)
        with websocket_client(url, first_photo_camera(data)) as renders:
            rates = clock.rates(skip, steps)
            began, ended = clock.samples[skip][0], clock.samples[skip + steps][0]
            return (*rates, [f"{report[8:]}, {when - began:+.0f} s" for when, report in renders if when <= ended])
    finally:
        process.kill()


def without_viewer(output: Path, data: Path, skip: int, steps: int, extra: Sequence[str]) -> Rates:
    command = train_command(output, "none", data, extra)
    process = subprocess.Popen([*map(str, command)], cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        return (*StepClock(metrics_file(output, "none"), process.pid).rates(skip, steps), [])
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


def describe(rate: Rates) -> str:
    return f"{rate[0]:.3f} steps/s, {rate[1]:.3f} CPU s/step"


def change(viewer: float, plain: float) -> float:
    return viewer / plain - 1


def refresh_note(extra: Sequence[str]) -> str:
    """What renders of an unchanged view cost on average, by the viewer's design."""
    from cpast_studio.viewer.render_thread import CHUNK_SHARE_OF_STEP

    fraction = viewer_setting(extra, "refresh_fraction")
    slowdown = CHUNK_SHARE_OF_STEP / (1 + CHUNK_SHARE_OF_STEP)  # a chunk of half a step after each step
    return (
        f"Renders of the unchanged view (the model trained on) take at most {fraction:.0%} of the time "
        f"(--viewer.refresh-fraction: a render of s seconds waits s / {fraction:g} for the next), and "
        f"training runs {1 - slowdown:.0%} as fast during one (render chunks of {CHUNK_SHARE_OF_STEP:g} step "
        f"between steps): on average they cost at most {fraction * slowdown:.1%}, on top of the change measured "
        "above where no render falls into the timed steps."
    )


def write_results(rows, args) -> None:
    extra = f" -- {' '.join(args.extra)}" if args.extra else ""
    policy = f"OMP_WAIT_POLICY={os.environ['OMP_WAIT_POLICY']} " if "OMP_WAIT_POLICY" in os.environ else ""
    chromium = args.client == "chromium"
    client_column = "Chromium's CPU s/step" if chromium else "renders until the window's end (size, step, seconds; when)"
    lines = [
        "# Training speed with an idle browser on the viewer", "",
        f"`{policy}python benchmarks/viewer_overhead.py --steps {args.steps} --skip {args.skip} --repeats {args.repeats} --client {args.client}{extra}`",
        f"(neus-w-fast on the demo scene, CPU): steps {args.skip}..{args.skip + args.steps} of a run without the viewer and of",
        f"one with it and an idle {args.client} client.", "",
        f"| repeat | steps/s, no viewer | steps/s, idle client | change | CPU s/step, no viewer | CPU s/step, idle client | change | {client_column} |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for repeat, plain, viewer in rows:
        client = f"{viewer[2]:.3f}" if chromium else "; ".join(viewer[3])
        lines.append(
            f"| {repeat} | {plain[0]:.3f} | {viewer[0]:.3f} | {change(viewer[0], plain[0]):+.1%} "
            f"| {plain[1]:.3f} | {viewer[1]:.3f} | {change(viewer[1], plain[1]):+.1%} | {client} |"
        )
    speed = statistics.median(change(viewer[0], plain[0]) for _, plain, viewer in rows)
    cpu = statistics.median(change(viewer[1], plain[1]) for _, plain, viewer in rows)
    lines.append(f"| median | | | {speed:+.1%} | | | {cpu:+.1%} | |")
    lines += ["", refresh_note(args.extra)]
    RESULTS.mkdir(parents=True, exist_ok=True)
    path = RESULTS / f"viewer_overhead_{args.client}.md"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    print("\n".join(lines[-len(rows) - 3 :]))
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
