"""ns-extract-mesh --color-confidence: which vertices a training color photo sees, as a PLY
property and as a second mesh colored by it (the demo scene's photos, an untrained model)."""

import copy
from pathlib import Path

import numpy as np
import pytest
import torch
import trimesh

from cpast_studio.exporter.export_mesh import SEEN_COLOR, UNSEEN_COLOR, confidence_mesh_path, export_surface_mesh
from method_configs import neus_w_fast

DEMO = Path(__file__).resolve().parents[2] / "examples" / "theater"


@pytest.fixture(scope="module")
def pipeline():
    config = copy.deepcopy(neus_w_fast.config.pipeline)
    config.datamanager.dataparser.data = DEMO
    config.datamanager.dataparser.max_image_size = 48
    config.model.sdf_field.hash_log2_size = 12
    return config.setup(device=torch.device("cpu"), seed=0, load_eval=False)


def seen_flags(path: Path) -> np.ndarray:
    return trimesh.load(path, process=False).metadata["_ply_raw"]["vertex"]["data"]["seen_by_color"]


def test_the_demo_colour_photos_see_part_of_the_surface(pipeline, tmp_path):
    path = export_surface_mesh(pipeline, tmp_path / "mesh.ply", resolution=32, color_confidence=True)
    flags = seen_flags(path)
    assert set(np.unique(flags)) == {0, 1}  # the initial sphere: seen from the color photos' side only
    confidence = trimesh.load(confidence_mesh_path(path), process=False)
    colors = confidence.visual.vertex_colors
    assert np.array_equal(colors[flags == 1], np.tile(SEEN_COLOR, ((flags == 1).sum(), 1)))
    assert np.array_equal(colors[flags == 0], np.tile(UNSEEN_COLOR, ((flags == 0).sum(), 1)))
    assert np.array_equal(seen_flags(confidence_mesh_path(path)), flags)
    assert np.allclose(confidence.vertices, trimesh.load(path, process=False).vertices)


def test_with_only_gray_photos_no_vertex_is_seen_in_color(pipeline, tmp_path):
    is_gray = pipeline.datamanager.train_is_gray.clone()
    pipeline.datamanager.train_is_gray[:] = True
    try:
        path = export_surface_mesh(pipeline, tmp_path / "mesh.ply", resolution=32, color_confidence=True)
    finally:
        pipeline.datamanager.train_is_gray.copy_(is_gray)
    assert not seen_flags(path).any()


def test_without_the_option_the_mesh_is_as_before(pipeline, tmp_path):
    path = export_surface_mesh(pipeline, tmp_path / "mesh.ply", resolution=32)
    assert b"seen_by_color" not in path.read_bytes()[:600]
    assert not confidence_mesh_path(path).exists()


def test_unseen_vertices_are_colored_from_the_measured_ones_by_position_and_slope(pipeline, tmp_path, monkeypatch):
    import cpast_studio.exporter.export_mesh as export_mesh

    calls, carry = [], export_mesh.carry_color_to_unseen

    def recording(colors, seen, positions, slopes):
        calls.append((colors, seen, positions, slopes, carry(colors, seen, positions, slopes)))
        return calls[-1][-1]
    monkeypatch.setattr(export_mesh, "carry_color_to_unseen", recording)
    path = export_surface_mesh(pipeline, tmp_path / "mesh.ply", resolution=32, color_confidence=True)
    (field, seen, positions, slopes, carried), = calls
    assert np.array_equal(seen, seen_flags(path) == 1) and 0 < seen.sum() < len(seen)
    assert positions.shape == (len(seen), 3)
    # the untrained model's sphere, in a frame whose +z is the cameras' up: its slope is |z| / radius
    radius = np.linalg.norm(positions, axis=1)
    assert slopes.shape == (len(seen),) and np.percentile(np.abs(slopes - np.abs(positions[:, 2]) / radius), 90) < 0.1  # 0.06 at 32^3
    saved = trimesh.load(path, process=False).visual.vertex_colors[:, :3]
    assert np.array_equal(saved, np.round(carried * 255).astype(np.uint8))
    assert np.array_equal(saved[seen], np.round(field[seen] * 255).astype(np.uint8))
    assert np.abs(carried[~seen] - field[~seen]).max() > 0.01  # the untrained field's own colors differ


def test_the_field_option_keeps_the_fields_colors(pipeline, tmp_path, monkeypatch):
    import cpast_studio.exporter.export_mesh as export_mesh

    monkeypatch.setattr(export_mesh, "carry_color_to_unseen", lambda *args: pytest.fail("colors carried"))
    export_surface_mesh(pipeline, tmp_path / "mesh.ply", resolution=32, unseen_color="field")


def test_with_only_color_photos_every_photographed_color_is_measured_and_kept(pipeline, tmp_path, monkeypatch):
    import cpast_studio.exporter.export_mesh as export_mesh

    monkeypatch.setattr(export_mesh, "carry_color_to_unseen", lambda *args: pytest.fail("colors carried"))
    monkeypatch.setattr(pipeline.datamanager, "train_is_gray", torch.zeros_like(pipeline.datamanager.train_is_gray))
    export_surface_mesh(pipeline, tmp_path / "mesh.ply", resolution=32)
