"""End to end through the console scripts: ns-train on the demo scene, ns-extract-mesh, resume."""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

pytestmark = pytest.mark.slow  # runs ns-train and ns-extract-mesh: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
SCRIPTS = Path(sys.executable).parent


def run_script(name, *args, check=True, cwd=REPO):
    result = subprocess.run(
        [str(SCRIPTS / name), *map(str, args)], capture_output=True, text=True, cwd=cwd, timeout=600,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    if check and result.returncode != 0:
        raise AssertionError(f"{name} failed ({result.returncode}):\n{result.stdout}\n{result.stderr}")
    return result


def train(output_dir, timestamp, steps, *extra):
    run_script(
        "ns-train", "neus-w-fast", "--data", DEMO.relative_to(REPO), "--output-dir", output_dir, "--experiment-name", "demo",
        "--timestamp", timestamp, "--max-num-iterations", steps, "--vis", "none", "--machine.device-type", "cpu",
        "--pipeline.datamanager.train-num-rays-per-batch", 64, "--steps-per-save", 2, "--mesh-resolution", 32,
        "--steps-per-eval-batch", 0, "--steps-per-log", 1, *extra,
    )
    return output_dir / "demo" / "neus-w-fast" / timestamp


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    return train(tmp_path_factory.mktemp("runs"), "straight", 6)


def test_train_writes_the_run_layout(short_run):
    assert (short_run / "config.yml").is_file()
    transform = json.loads((short_run / "dataparser_transforms.json").read_text())
    assert np.asarray(transform["transform"]).shape == (3, 4) and transform["scale"] > 0
    checkpoints = sorted((short_run / "nerfstudio_models").glob("step-*.ckpt"))
    assert [c.name for c in checkpoints] == ["step-000000005.ckpt"]
    payload = torch.load(checkpoints[0], weights_only=False)
    assert {"step", "pipeline", "optimizers", "schedulers", "scalers"} <= set(payload)
    metrics = [json.loads(line) for line in (short_run / "metrics.jsonl").read_text().splitlines()]
    assert metrics[0]["step"] == 0 and metrics[-1]["step"] == 5
    assert all(np.isfinite(m["loss"]) for m in metrics)
    mesh = trimesh.load(short_run / "mesh.ply", process=False)
    assert len(mesh.faces) > 0


def test_extract_mesh_is_colored_and_in_the_colmap_frame(short_run, tmp_path):
    output = tmp_path / "mesh.ply"
    # From another folder than the one ns-train ran in, which was given the data folder relative to it.
    run_script("ns-extract-mesh", "--load-config", short_run / "config.yml", "--output-path", output, "--resolution", 48,
               cwd=tmp_path)
    mesh = trimesh.load(output, process=False)
    assert mesh.is_watertight
    colors = np.asarray(mesh.visual.vertex_colors)
    assert colors.shape == (len(mesh.vertices), 4) and colors[:, :3].std() > 0
    # After 6 steps the SDF is still the initial sphere inside the scene sphere: in world
    # coordinates the mesh must sit inside the scene sphere the dataparser derived.
    transform = json.loads((short_run / "dataparser_transforms.json").read_text())
    rotation, translation = np.asarray(transform["transform"])[:, :3], np.asarray(transform["transform"])[:, 3]
    normalized = transform["scale"] * (mesh.vertices @ rotation.T + translation)
    assert np.linalg.norm(normalized, axis=1).max() <= 1.0 + 1e-3


def test_resume_continues_from_the_checkpoint_with_the_same_result(short_run, tmp_path):
    first = train(tmp_path, "first", 4)
    resumed = train(tmp_path, "resumed", 6, "--load-dir", first / "nerfstudio_models")
    metrics = [json.loads(line) for line in (resumed / "metrics.jsonl").read_text().splitlines()]
    assert metrics[0]["step"] == 4
    # Deterministic kernels (the default) make the resumed run bit-identical to the straight one:
    # weights, optimizer, schedule and the ray sampler were all restored.
    straight_metrics = [json.loads(line) for line in (short_run / "metrics.jsonl").read_text().splitlines()]
    assert [m["loss"] for m in metrics] == [m["loss"] for m in straight_metrics[4:]]
    straight = torch.load(short_run / "nerfstudio_models" / "step-000000005.ckpt", weights_only=False)
    continued = torch.load(resumed / "nerfstudio_models" / "step-000000005.ckpt", weights_only=False)
    for name, value in straight["pipeline"].items():
        assert torch.equal(value, continued["pipeline"][name]), name


def test_bad_data_folder_is_one_line_and_exit_2(tmp_path):
    result = run_script("ns-train", "neus-w-fast", "--data", tmp_path / "missing", check=False)
    assert result.returncode == 2
    assert result.stderr.strip().splitlines() == [f"error: {tmp_path / 'missing'}: data folder not found"]


def test_heritage_recon_scene_trains_its_regime_and_meshes_in_the_gt_frame(heritage_scene, tmp_path):
    """ns-train on a Heritage-Recon folder (found from its files) with the paper's regime flags:
    the choice lands in config.yml and dataparser_images.json, the log says what trains and what
    the semantic maps mask; ns-extract-mesh --frame gt maps the mesh by sfm2gt, in doubles."""
    import yaml

    result = run_script(
        "ns-train", "neus-w-fast", "--data", heritage_scene, "--output-dir", tmp_path, "--timestamp", "hr",
        "--max-num-iterations", 2, "--vis", "none", "--machine.device-type", "cpu", "--mesh-resolution", 0,
        "--pipeline.datamanager.train-num-rays-per-batch", 64, "--steps-per-eval-batch", 0,
        "--pipeline.datamanager.dataparser.train-subset", 3, "--pipeline.datamanager.dataparser.gray-fraction", 0.9,
    )
    run = tmp_path / "theater" / "neus-w-fast" / "hr"
    selection = json.loads((run / "dataparser_images.json").read_text(encoding="utf-8"))
    assert selection["layout"] == "heritage-recon" and len(selection["train"]) == 3 and len(selection["eval"]) == 1
    assert len(selection["turned_gray"]) == 2 and len(selection["left_out"]) == 1
    saved = (run / "config.yml").read_text()
    assert "gray_fraction: 0.9" in saved and "train_subset: 3" in saved
    assert "3 training and 1 eval images, 1 left out (not in the tsv)" in result.stdout
    assert "Loading eval images: masks take out" in result.stdout

    run_script("ns-extract-mesh", "--load-config", run / "config.yml", "--output-path", tmp_path / "sfm.ply", "--resolution", 24)
    run_script("ns-extract-mesh", "--load-config", run / "config.yml", "--output-path", tmp_path / "gt.ply", "--resolution", 24,
               "--frame", "gt", "--scene-config", heritage_scene / "config.yaml")
    sfm2gt = np.asarray(yaml.safe_load((heritage_scene / "config.yaml").read_text())["sfm2gt"])
    in_sfm = trimesh.load(tmp_path / "sfm.ply", process=False)
    in_gt = trimesh.load(tmp_path / "gt.ply", process=False)
    assert b"property double x" in (tmp_path / "gt.ply").read_bytes()[:300]
    assert np.abs(in_gt.vertices - (in_sfm.vertices @ sfm2gt[:3, :3].T + sfm2gt[:3, 3])).max() < 1e-3  # float32 sfm.ply
    assert np.array_equal(in_gt.visual.vertex_colors, in_sfm.visual.vertex_colors)
