"""Training learns: ns-train cpast-fast, shrunk to a short run, on a tiny generated box whose
surface and face colors are known exactly (tests/box_scene.py: 8 photos of 64 x 48 px, 2 in
color, 6 gray; dense points in COLMAP's format). The loss falls, the mesh it writes lies on the
box, and each face of the mesh has that face's hue.

A frozen optimizer, a loss of the wrong sign, photos or mesh colors with their channels
swapped, or colors queried in the wrong frame fail here."""

import json
from pathlib import Path

import numpy as np
import pytest
import trimesh

from box_scene import BOX_HI, BOX_LO, FACE_NORMALS, face_chromaticity, make_box_scene
from cpast_studio.evaluation.mesh_metrics import SurfaceIndex, chromaticity, sample_surface
from short_run import train_shrunk

pytestmark = pytest.mark.slow  # trains ns-train end to end: not in the fast subset (docs/dependencies.md)

STEPS = 150  # about 30 s on a quiet machine
MESH_RESOLUTION = 64  # cells of 3.8 cm over the scene sphere (the box: 160 x 120 x 100 cm)
BOX_WIDTH = float(np.max(BOX_HI - BOX_LO))


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """(scene, run folder) of the short run, with its mesh."""
    root = tmp_path_factory.mktemp("learning")
    scene = make_box_scene(root / "box")
    return scene, train_shrunk(scene.root, root / "runs", "box", STEPS, MESH_RESOLUTION)


def logged(run: Path) -> list:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def test_the_loss_falls_and_the_renderings_match_the_photos(trained):
    _, run = trained
    metrics = logged(run)
    first, last = metrics[0], metrics[-3:]  # the last three logs: a single step's batch is noisy
    assert first["step"] == 0 and last[-1]["step"] == STEPS - 1
    final = {name: np.mean([m[name] for m in last]) for name in ("loss", "rgb_loss", "geometry_loss", "psnr")}
    assert 0 < final["loss"] < first["loss"] / 20  # measured: 0.16 -> 0.0028
    assert 0 < final["rgb_loss"] < first["rgb_loss"] / 10
    assert 0 < final["geometry_loss"] < first["geometry_loss"] / 10
    assert first["psnr"] < 13 and final["psnr"] > 18  # of the batch's rays (measured: 10.8 -> 19.6)


def test_the_mesh_lies_on_the_box(trained):
    """Both ways, the mesh's surface near the box (accuracy) and the box's near the mesh
    (completeness): within 0.6% of the box's width on average and 1.5% at the 95th percentile
    (measured: 0.2% and 0.6-0.8%; the start, a sphere, is 13 cm = 8% away on average; a mesh
    mapped 2% too large into the world frame fails)."""
    scene, run = trained
    mesh = trimesh.load(run / "mesh.ply", process=False)
    accuracy = scene.distance_to_box(sample_surface(mesh, 20_000).points)
    box = trimesh.creation.box(extents=BOX_HI - BOX_LO)
    box.apply_translation((BOX_LO + BOX_HI) / 2)
    in_local_metres = trimesh.Trimesh(scene.to_local(np.asarray(mesh.vertices)), mesh.faces, process=False)
    completeness = SurfaceIndex(in_local_metres).closest_points(sample_surface(box, 20_000).points, cap=1.0)[0]
    for distances in (accuracy, completeness):
        assert np.mean(distances) < 0.006 * BOX_WIDTH and np.percentile(distances, 95) < 0.015 * BOX_WIDTH


def face_samples(scene, run: Path):
    """Points on the mesh within 2 cm of the box, their colors [n, 3] in [0, 1] and nearest face [n]."""
    samples = sample_surface(trimesh.load(run / "mesh.ply", process=False), 20_000)
    near = scene.distance_to_box(samples.points) < 0.02
    return samples.colors[near], scene.nearest_face(samples.points[near])


def test_each_face_of_the_mesh_has_its_hue(trained):
    """Each face's median chromaticity within 0.06 (L1) of the photos' (measured: 0.001 to 0.031;
    a gray mesh is 0.29 to 0.48 away, and any swap of channels moves some face by 0.49 or more),
    though only 2 of the 8 photos are in color and their exposures differ 3-fold."""
    colors, faces = face_samples(*trained)
    expected = face_chromaticity()
    for face in range(len(FACE_NORMALS)):
        assert (faces == face).sum() > 500, face
        median = np.median(chromaticity(colors[faces == face]), axis=0)
        assert np.abs(median - expected[face]).sum() < 0.06, (face, median, expected[face])
