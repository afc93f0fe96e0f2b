"""How well `ns-process-data images` poses the generator's textured photo sets (issue 18).

    python benchmarks/sfm.py                       # theater (the issue's set) and chapel (unseen)
    python benchmarks/sfm.py --sets theater        # one of them
    python benchmarks/sfm.py --sets theater-one-camera chapel-one-camera   # from one camera, --camera-mode single

Each set is generated once into --cache (examples/make_synthetic_scene.py --textured
--photos-only: photos/ with masks, truth/ apart; the theater takes ~7 minutes on 2 cores, the
chapel ~5) and posed from its photos alone; the posed cameras are compared with the
true ones after a robust similarity alignment (examples/synthetic/pose_errors.py). A photo counts
as accurate with rotation error under 1 degree and camera-centre error under 1% of the
building's width. Prints a table and writes benchmarks/results/sfm.md and sfm.json (sfm_<sets>.* for other sets).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap: PNG writes hang otherwise)
import pycolmap

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "examples"))
sys.path.insert(0, str(REPO / "benchmarks"))
from speed import machine  # noqa: E402
from synthetic.pose_errors import pose_errors  # noqa: E402

RESULTS = REPO / "benchmarks" / "results"
SETS = {
    "theater": ["--scene", "theater", "--seed", "0", "--num-views", "40", "--photo-size", "800", "1600"],
    "chapel": ["--scene", "chapel", "--seed", "0", "--num-views", "40", "--photo-size", "800", "1600"],
    "town_hall": ["--scene", "town_hall", "--seed", "0", "--num-views", "40", "--photo-size", "640", "1280"],
}
SETS.update({f"{name}-one-camera": SETS[name] + ["--one-camera"] for name in list(SETS)})
"""The issue's set (40 photos, 800-1600 px), two buildings the tests do not pose (Done when: 640 px and
larger; the town hall's set is new on 2026-12-24), and each from one camera, as one photographer's photos are."""
DEFAULT_SETS = ["theater", "chapel"]
PROCESS_FLAGS = {name: ["--camera-mode", "single"] for name in SETS if name.endswith("-one-camera")}
"""ns-process-data flags per set beyond the defaults: one camera, one set of intrinsics."""
GENERATOR_FLAGS = ["--textured", "--photos-only", "--supersample", "1"]


def photo_set(cache: Path, name: str) -> Path:
    """The set's folder (photos/, truth/), generated when missing."""
    folder = cache / name
    if not (folder / "truth" / "scene.json").is_file():
        command = [sys.executable, str(REPO / "examples" / "make_synthetic_scene.py"), "--output", str(folder), *SETS[name],
                   *GENERATOR_FLAGS]
        print(f"generating {name}: {' '.join(command[1:])}", flush=True)
        subprocess.run(command, check=True)
    return folder


def pose_set(folder: Path, workspace: Path, flags: list) -> float:
    """Seconds `ns-process-data images` takes on the set's photos."""
    command = [sys.executable, "-m", "cpast_dataparser.process_data.command", "images", "--data", str(folder / "photos"),
               "--output-dir", str(workspace), "--overwrite",
               "--skip-dense", *flags]  # poses only: dense/ is measured by benchmarks/dense.py
    print(f"posing: ns-process-data {' '.join(command[3:])}", flush=True)
    start = time.time()
    subprocess.run(command, check=True)
    return time.time() - start


def measure(name: str, folder: Path, workspace: Path, seconds: float) -> dict:
    metadata = json.loads((folder / "truth" / "scene.json").read_text(encoding="utf-8"))
    truth = pycolmap.Reconstruction(str(folder / "truth" / "sparse" / "0"))
    model = pycolmap.Reconstruction(str(workspace / "sparse" / "0"))
    sizes = [max(image["width"], image["height"]) for image in metadata["images"]]
    errors = pose_errors(model, truth, metadata["building_width"])
    return {"set": name, "generator": SETS[name] + GENERATOR_FLAGS, "process_flags": PROCESS_FLAGS.get(name, []),
            "long_side_px": [min(sizes), max(sizes)],
            "seconds": round(seconds, 1), **errors.summary()}


def table(rows: list, info: dict) -> str:
    lines = [f"{info['date']}, {info['machine']['cpu']} ({info['machine']['cores']} cores, shared: load average "
             f"{info['machine']['load_average'][0]:.1f} at the start), pycolmap {pycolmap.__version__}. "
             "Accurate: rotation < 1 degree and centre < 1% of the width after a similarity alignment.", "",
             "| set | photos | long side px | posed | accurate | accurate % | rotation median / max deg "
             "| centre median / max % width | time s |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        rotation = f"{row['rotation_median_deg']:.2f} / {row['rotation_max_deg']:.2f}" if row["posed"] else "-"
        center = f"{100 * row['center_median_width']:.2f} / {100 * row['center_max_width']:.2f}" if row["posed"] else "-"
        lines.append(f"| {row['set']} | {row['photos']} | {row['long_side_px'][0]}-{row['long_side_px'][1]} | {row['posed']} "
                     f"| {row['accurate']} | {100 * row['accurate_fraction']:.0f} | {rotation} | {center} | {row['seconds']:.0f} |")
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--sets", nargs="+", choices=sorted(SETS), default=DEFAULT_SETS)
    parser.add_argument("--cache", type=Path, default=Path("/tmp/cpast_sfm_sets"), help="where the sets are generated once")
    parser.add_argument("--workspaces", type=Path, default=Path("/tmp/cpast_sfm_workspaces"), help="the posed workspaces")
    args = parser.parse_args()
    info = run_info("sfm.py")
    rows = []
    for name in args.sets:
        folder = photo_set(args.cache, name)
        seconds = pose_set(folder, args.workspaces / name, PROCESS_FLAGS.get(name, []))
        rows.append(measure(name, folder, args.workspaces / name, seconds))
        print(table(rows, info), flush=True)
    write_results(results_stem("sfm", args.sets, DEFAULT_SETS), rows, info, table(rows, info))


def results_stem(stem: str, sets: list, default_sets: list) -> str:
    """`stem` for the default sets (the results the docs quote), `stem`_<sets> for others, so they do not overwrite them."""
    return stem if sets == default_sets else f"{stem}_" + "_".join(sets)


def run_info(script: str) -> dict:
    """When, on what machine and by which command a benchmark ran: the header of its results."""
    return {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()), "machine": machine(),
            "command": f"python benchmarks/{script} " + " ".join(sys.argv[1:])}


def write_results(stem: str, rows: list, info: dict, table_text: str) -> None:
    """benchmarks/results/<stem>.json (info and rows) and <stem>.md (the command, then the table)."""
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / f"{stem}.json").write_text(json.dumps({**info, "rows": rows}, indent=1), encoding="utf-8")
    (RESULTS / f"{stem}.md").write_text(f"`{info['command']}`\n\n" + table_text, encoding="utf-8")
    print(f"wrote {RESULTS / stem}.md and .json")


if __name__ == "__main__":
    main()
