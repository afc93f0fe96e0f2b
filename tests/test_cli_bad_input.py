"""Bad input to the ns-* commands: one line naming the file and the problem, exit status 2, no
traceback (--debug shows it), and nothing already written is touched."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import cv2  # noqa: F401  (before pycolmap)
import numpy as np
import pycolmap
import pytest

from cpast_studio.scripts import extract_mesh as extract_mesh_script
from cpast_studio.scripts import train as train_script

pytestmark = pytest.mark.slow  # runs the ns-* commands: not in the fast subset (docs/dependencies.md)

REPO = Path(__file__).resolve().parents[1]
DEMO = REPO / "examples" / "theater"
FAST_FLAGS = ("--vis", "none", "--max-num-iterations", "1", "--mesh-resolution", "0", "--machine.device-type", "cpu")


@pytest.fixture
def workspace(tmp_path):
    """A copy of the demo scene to break (its names have spaces and accents, as archives do)."""
    return Path(shutil.copytree(DEMO, tmp_path / "théâtre copy"))


def run_in_process(capsys, monkeypatch, entrypoint, *args) -> str:
    """Run a command in this process (no torch import per case); return its error line (progress
    bars of work already started may precede it)."""
    monkeypatch.setattr(sys, "argv", ["ns-command", *map(str, args)])
    with pytest.raises(SystemExit) as exit_info:
        entrypoint()
    assert exit_info.value.code == 2
    stderr = capsys.readouterr().err
    errors = [line for line in stderr.splitlines() if line.startswith("error: ")]
    assert len(errors) == 1 and stderr.rstrip().endswith(errors[0]) and "Traceback" not in stderr, stderr
    return errors[0]


def ns_train_error(capsys, monkeypatch, data: Path, *extra) -> str:
    return run_in_process(capsys, monkeypatch, train_script.entrypoint, "neus-w-fast", "--data", data, *FAST_FLAGS, *extra)


def rewrite_model(workspace: Path, edit) -> None:
    """Edit the sparse model with pycolmap and write it back (both copies the dataparser reads)."""
    for folder in (workspace / "sparse" / "0", workspace / "dense" / "sparse"):
        reconstruction = pycolmap.Reconstruction(str(folder))
        edit(reconstruction)
        reconstruction.write(str(folder))


def remove_points(reconstruction):
    for point_id in list(reconstruction.point3D_ids()):
        reconstruction.delete_point3D(point_id)


def keep_one_image(reconstruction):
    for frame_id in list(reconstruction.reg_frame_ids())[1:]:
        reconstruction.deregister_frame(frame_id)


def break_first_ply_point(workspace: Path) -> None:
    """Set x of the first vertex of the binary fused.ply to NaN."""
    path = workspace / "dense" / "fused.ply"
    data = bytearray(path.read_bytes())
    header_end = data.index(b"end_header\n") + len(b"end_header\n")
    data[header_end:header_end + 4] = np.float32(np.nan).tobytes()
    path.write_bytes(bytes(data))


def test_missing_data_folder(capsys, monkeypatch, tmp_path):
    line = ns_train_error(capsys, monkeypatch, tmp_path / "nowhere")
    assert line == f"error: {tmp_path / 'nowhere'}: data folder not found"


def test_no_sparse_model_points_to_ns_process_data(capsys, monkeypatch, workspace):
    shutil.rmtree(workspace / "sparse")
    shutil.rmtree(workspace / "dense" / "sparse")
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert "no COLMAP sparse model found" in line and "ns-process-data images" in line


def test_model_image_missing_from_images(capsys, monkeypatch, workspace):
    (workspace / "images" / "img_002.png").unlink()
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line.startswith(f"error: {workspace / 'images' / 'img_002.png'}: image of the COLMAP model not found")


@pytest.mark.parametrize("content, problem", [(b"", "image file is empty (0 bytes)"), (b"\x89PNG\r\n garbage", "not a readable image file")])
def test_zero_byte_or_unreadable_image(capsys, monkeypatch, workspace, content, problem):
    (workspace / "images" / "Théâtre 1908.png").write_bytes(content)
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line.startswith(f"error: {workspace / 'images' / 'Théâtre 1908.png'}: {problem}")


def test_mask_of_the_wrong_size(capsys, monkeypatch, workspace):
    mask = next((workspace / "masks").glob("*.png"))
    cv2.imwrite(str(mask), np.full((10, 30), 255, np.uint8))
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line.startswith(f"error: {mask}: mask is 30x10 pixels but its COLMAP camera is")


def test_truncated_vis_file(capsys, monkeypatch, workspace):
    vis = workspace / "dense" / "fused.ply.vis"
    vis.write_bytes(vis.read_bytes()[: vis.stat().st_size // 2])
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line.startswith(f"error: {vis}: truncated")


def test_vis_file_of_another_point_cloud(capsys, monkeypatch, workspace):
    vis = workspace / "dense" / "fused.ply.vis"
    data = bytearray(vis.read_bytes())
    stored = int(np.frombuffer(bytes(data[:8]), "<u8")[0])
    data[:8] = np.uint64(stored + 1).tobytes()
    vis.write_bytes(bytes(data))
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line == f"error: {vis}: lists {stored + 1} points but the PLY file has {stored}."


def test_nan_dense_points(capsys, monkeypatch, workspace):
    break_first_ply_point(workspace)
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line == f"error: {workspace / 'dense' / 'fused.ply'}: 1 points are NaN or infinite."


def test_no_sparse_points(capsys, monkeypatch, workspace):
    rewrite_model(workspace, remove_points)
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert "the COLMAP model has no 3D points" in line and str(workspace / "sparse" / "0") in line


def test_fewer_than_two_registered_images(capsys, monkeypatch, workspace):
    rewrite_model(workspace, keep_one_image)
    line = ns_train_error(capsys, monkeypatch, workspace)
    assert line == f"error: {workspace / 'sparse' / '0'}: only 1 registered image(s); at least 2 are needed."


def test_config_from_another_version(capsys, monkeypatch, tmp_path):
    config = tmp_path / "config.yml"
    config.write_text("!!python/object:nerfstudio.engine.trainer.TrainerConfig\nmethod_name: nerfacto\n")
    line = run_in_process(capsys, monkeypatch, extract_mesh_script.entrypoint, "--load-config", config)
    assert line.startswith(f"error: {config}: not a config.yml of this cpast version")


def test_corrupt_checkpoint_leaves_it_as_it_was(capsys, monkeypatch, tmp_path):
    checkpoints = tmp_path / "nerfstudio_models"
    checkpoints.mkdir()
    corrupt = checkpoints / "step-000000010.ckpt"
    corrupt.write_bytes(b"PK\x03\x04 half a zip file")
    line = ns_train_error(capsys, monkeypatch, DEMO, "--load-dir", checkpoints, "--output-dir", tmp_path / "out")
    assert line == f"error: {corrupt}: not a readable checkpoint (RuntimeError)"
    assert corrupt.read_bytes() == b"PK\x03\x04 half a zip file"
    assert not (tmp_path / "out").exists()


def test_the_real_command_exits_2_without_traceback_and_debug_shows_it(tmp_path):
    command = [str(Path(sys.executable).parent / "ns-train"), "neus-w-fast", "--data", str(tmp_path / "nowhere"), *FAST_FLAGS]
    environment = {**os.environ, "PYTHONWARNINGS": "ignore"}
    environment.pop("CPAST_DEBUG", None)
    plain = subprocess.run(command, capture_output=True, text=True, env=environment, timeout=120)
    assert plain.returncode == 2 and "Traceback" not in plain.stderr
    debug = subprocess.run([*command, "--debug"], capture_output=True, text=True, env=environment, timeout=120)
    assert debug.returncode != 0 and "Traceback (most recent call last)" in debug.stderr
    assert "CpastUserError" in debug.stderr


def test_checkpoint_of_another_model(capsys, monkeypatch, tmp_path):
    import torch

    checkpoints = tmp_path / "nerfstudio_models"
    checkpoints.mkdir()
    foreign = checkpoints / "step-000000003.ckpt"
    torch.save({"step": 3, "pipeline": {"_model.something_else": torch.zeros(2)}}, foreign)
    line = ns_train_error(capsys, monkeypatch, DEMO, "--load-dir", checkpoints, "--output-dir", tmp_path / "out")
    assert line.startswith(f"error: {foreign}: does not fit this model (Error(s) in loading state_dict")
