"""Tests for the seam-free block marching cubes exporter (analytic SDFs, fast)."""

import numpy as np
import pytest
import torch
import trimesh

from cpast_studio.exporter import marching_cubes as mc
from cpast_studio.exporter.marching_cubes import extract_mesh
from cpast_studio.exporter.mesh_io import save_mesh, transform_mesh_to_world

CENTER = torch.tensor([0.1, -0.2, 0.05])
RADIUS = 0.5


def sphere_sdf(points):  # [n, 3] -> [n]
    return (points - CENTER).norm(dim=-1) - RADIUS


def box_sdf(points, half_size=0.7):  # [n, 3] -> [n, 1], exact box SDF
    q = points.abs() - half_size
    outside = q.clamp(min=0.0).norm(dim=-1)
    inside = q.max(dim=-1).values.clamp(max=0.0)
    return (outside + inside)[:, None]


def position_color(points):  # [n, 3] -> rgb [n, 3] in [0, 1]
    return (points + 1.0) / 2.0


def assert_closed(mesh):
    assert len(mesh.faces) > 0
    assert mesh.is_watertight
    assert mesh.is_winding_consistent
    assert mesh.body_count == 1
    assert mesh.volume > 0  # normals point outwards


def test_sphere_in_many_blocks_is_one_closed_accurate_surface():
    mesh = extract_mesh(sphere_sdf, None, resolution=64, block_size=16, progress=False)
    assert_closed(mesh)
    cell = 2.0 / 64
    distances = np.linalg.norm(mesh.vertices - CENTER.numpy(), axis=1)
    assert np.abs(distances - RADIUS).max() < cell / 2
    assert mesh.volume == pytest.approx(4.0 / 3.0 * np.pi * RADIUS**3, rel=0.02)
    assert mesh.visual.kind is None  # no color_fn, no vertex colors


def test_blocks_share_vertices_without_seams():
    many_blocks = extract_mesh(sphere_sdf, None, resolution=64, block_size=16, progress=False)
    one_block = extract_mesh(sphere_sdf, None, resolution=64, block_size=64, progress=False)
    assert len(many_blocks.vertices) == len(one_block.vertices)
    assert len(many_blocks.faces) == len(one_block.faces)
    assert len(np.unique(many_blocks.vertices, axis=0)) == len(many_blocks.vertices)
    # same surface up to float32 rounding of the block-local coordinates
    sorted_many = np.sort(many_blocks.vertices, axis=0)
    sorted_one = np.sort(one_block.vertices, axis=0)
    assert np.allclose(sorted_many, sorted_one, atol=1e-6)


def test_resolution_not_a_multiple_of_the_block_size():
    mesh = extract_mesh(sphere_sdf, None, resolution=50, block_size=16, progress=False)
    assert_closed(mesh)
    assert mesh.volume == pytest.approx(4.0 / 3.0 * np.pi * RADIUS**3, rel=0.02)


def test_box_larger_than_the_sphere_is_clipped_closed():
    mesh = extract_mesh(
        box_sdf, None, resolution=64, sphere_radius=0.8, block_size=16, progress=False
    )
    assert_closed(mesh)
    cell = 2.0 / 64
    assert np.linalg.norm(mesh.vertices, axis=1).max() < 0.8 + cell / 2
    assert np.abs(mesh.vertices).max() < 0.7 + cell / 2
    assert mesh.volume < 1.4**3  # corners were cut off


def test_everything_solid_is_closed_at_the_sphere_and_at_the_bounds():
    def solid(points):  # [n, 3] -> [n]
        return torch.full(points.shape[:1], -1.0)

    sphere = extract_mesh(solid, None, resolution=32, block_size=8, progress=False)
    assert_closed(sphere)  # the unit sphere touches the bounds: still closed
    assert sphere.volume == pytest.approx(4.0 / 3.0 * np.pi, rel=0.02)
    cube = extract_mesh(
        solid, None, resolution=32, block_size=8, sphere_radius=None, progress=False
    )
    assert_closed(cube)
    assert cube.volume == pytest.approx(8.0, rel=0.01)


def test_no_surface_gives_an_empty_mesh():
    def empty(points):  # [n, 3] -> [n]
        return points.norm(dim=-1) + 1.0

    mesh = extract_mesh(empty, position_color, resolution=16, progress=False)
    assert len(mesh.vertices) == 0 and len(mesh.faces) == 0


def test_blocks_without_surface_are_skipped(monkeypatch):
    meshed_blocks = []
    marching_cubes = mc.measure.marching_cubes

    def counting_marching_cubes(volume, *args, **kwargs):
        meshed_blocks.append((volume.min(), volume.max()))
        return marching_cubes(volume, *args, **kwargs)

    monkeypatch.setattr(mc.measure, "marching_cubes", counting_marching_cubes)
    small_center = torch.tensor([0.3, 0.3, 0.3])
    mesh = extract_mesh(lambda p: (p - small_center).norm(dim=-1) - 0.15, None,
                        resolution=64, block_size=16, progress=False)
    assert_closed(mesh)
    # blocks are 0.5 wide: the sphere (x, y, z in [0.15, 0.45]) lies in 1 of the 64 blocks
    assert len(meshed_blocks) == 1
    assert all(low < 0 < high for low, high in meshed_blocks)


def test_sdf_fn_gets_batches_on_the_device():
    batch_sizes = []

    def recording_sdf(points):
        batch_sizes.append(points.shape[0])
        assert points.device.type == "cpu" and points.shape[1] == 3
        assert not torch.is_grad_enabled()
        return sphere_sdf(points)[:, None]  # [n, 1] is accepted too

    extract_mesh(recording_sdf, None, resolution=32, block_size=16, batch_size=1000, device="cpu",
                 progress=False, coarse_stride=0)
    assert max(batch_sizes) <= 1000
    assert sum(batch_sizes) == 8 * 17**3  # 8 blocks of 17^3 vertices each, no coarse pass


def counting(sdf_fn, counts):
    def counted(points):
        counts.append(points.shape[0])
        return sdf_fn(points)

    return counted


def assert_same_mesh(a, b):
    assert len(a.faces) > 0
    assert np.array_equal(a.vertices, b.vertices) and np.array_equal(a.faces, b.faces)


def small_spheres_sdf(points):  # [n, 3] -> [n], exact: 12 spheres of radius 0.04..0.15 anywhere
    generator = torch.Generator().manual_seed(3)
    centers = torch.rand(12, 3, generator=generator) * 1.4 - 0.7
    radii = torch.rand(12, generator=generator) * 0.11 + 0.04
    return ((points[:, None, :] - centers).norm(dim=-1) - radii).min(dim=1).values


@pytest.mark.parametrize(
    "sdf_fn, resolution, block_size, sphere_radius",
    [(small_spheres_sdf, 96, 32, 1.0), (sphere_sdf, 50, 16, 1.0), (box_sdf, 64, 16, None), (box_sdf, 64, 16, 0.8)],
)
def test_coarse_pass_samples_near_the_surface_only_and_changes_nothing(sdf_fn, resolution, block_size, sphere_radius):
    full_counts, coarse_counts = [], []
    options = dict(resolution=resolution, block_size=block_size, sphere_radius=sphere_radius, progress=False)
    full = extract_mesh(counting(sdf_fn, full_counts), None, coarse_stride=0, **options)
    coarse = extract_mesh(counting(sdf_fn, coarse_counts), None, coarse_stride=2, **options)
    assert_same_mesh(coarse, full)
    assert coarse.is_watertight and coarse.is_winding_consistent
    assert sum(coarse_counts) < 0.6 * sum(full_counts)


def test_coarse_pass_skips_solid_and_empty_blocks():
    meshed = []
    marching_cubes = mc.measure.marching_cubes

    def counting_marching_cubes(volume, *args, **kwargs):
        meshed.append(volume.shape)
        return marching_cubes(volume, *args, **kwargs)

    big = lambda p: p.norm(dim=-1) - 0.9  # noqa: E731  a sphere filling most blocks
    options = dict(resolution=64, block_size=8, progress=False)
    counts = []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(mc.measure, "marching_cubes", counting_marching_cubes)
        coarse = extract_mesh(counting(big, counts), None, coarse_stride=2, **options)
    full = extract_mesh(big, None, coarse_stride=0, **options)
    assert_same_mesh(coarse, full)
    assert len(meshed) < 0.7 * 8**3  # the inside and the corners outside the sphere are skipped
    assert sum(counts) < 0.6 * 8**3 * 9**3  # the full grid: 8^3 blocks of 9^3 vertices


def test_coarse_pass_is_only_as_safe_as_its_lipschitz_bound():
    """A surface that the SDF hides from the coarse samples (|grad| far above the bound) is lost:
    the bound is an assumption, and a steep enough SDF breaks it."""
    def steep(points):  # [n, 3] -> [n]: a sphere of radius 0.1 whose SDF rises 40 times too fast
        return 40.0 * ((points - 0.33).norm(dim=-1) - 0.1)

    options = dict(resolution=64, block_size=16, progress=False)
    assert len(extract_mesh(steep, None, coarse_stride=0, **options).faces) > 0
    assert len(extract_mesh(steep, None, coarse_stride=8, lipschitz_bound=50.0, **options).faces) > 0
    assert len(extract_mesh(steep, None, coarse_stride=8, lipschitz_bound=2.0, **options).faces) == 0


def test_vertex_colors_come_from_color_fn():
    mesh = extract_mesh(sphere_sdf, position_color, resolution=32, block_size=16, progress=False)
    colors = np.asarray(mesh.visual.vertex_colors)  # [v, 4] uint8
    assert colors.dtype == np.uint8 and colors.shape == (len(mesh.vertices), 4)
    expected = position_color(torch.from_numpy(mesh.vertices)).numpy()
    assert np.abs(colors[:, :3] / 255.0 - expected).max() <= 1.0 / 255.0
    assert (colors[:, 3] == 255).all()


def random_rotation(rng, reflect):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if (np.linalg.det(q) < 0) != reflect:
        q[:, 0] = -q[:, 0]
    return q


@pytest.mark.parametrize("reflect", [False, True])
def test_transform_to_world_round_trip(reflect):
    rng = np.random.default_rng(7)
    rotation, translation, scale = random_rotation(rng, reflect), rng.normal(size=3), 0.37
    transform = np.concatenate([rotation, translation[:, None]], axis=1)  # [3, 4]
    normalized = extract_mesh(
        sphere_sdf, position_color, resolution=32, block_size=16, progress=False
    )

    world = transform_mesh_to_world(normalized, transform, scale)

    back = scale * (world.vertices @ rotation.T + translation)  # [v, 3]
    assert np.allclose(back, normalized.vertices, atol=1e-9)
    assert np.array_equal(world.visual.vertex_colors, normalized.visual.vertex_colors)
    assert world.is_watertight and world.is_winding_consistent
    assert world.volume == pytest.approx(normalized.volume / scale**3, rel=1e-9)  # still outwards


def test_save_mesh_writes_binary_ply_with_colors(tmp_path):
    mesh = extract_mesh(sphere_sdf, position_color, resolution=16, block_size=8, progress=False)
    path = tmp_path / "new" / "folder" / "mesh.ply"
    path.parent.mkdir(parents=True)
    path.write_bytes(b"old contents")

    save_mesh(mesh, path)

    assert path.read_bytes().startswith(b"ply\nformat binary_little_endian")
    assert [p.name for p in path.parent.iterdir()] == ["mesh.ply"]  # no temporary file left
    loaded = trimesh.load(path, process=False)
    assert np.allclose(loaded.vertices, mesh.vertices, atol=1e-6)
    assert np.array_equal(loaded.faces, mesh.faces)
    assert np.array_equal(loaded.visual.vertex_colors, mesh.visual.vertex_colors)
    save_mesh(mesh, tmp_path / "other" / "mesh.ply")  # creates missing folders
    assert (tmp_path / "other" / "mesh.ply").exists()


def test_save_mesh_keeps_centimetres_of_georeferenced_vertices(tmp_path):
    """A mesh ~5.8e6 m from the origin (a UTM northing) is written with double vertices, which
    trimesh reads back to the micrometre; near the origin float32 stays."""
    mesh = extract_mesh(sphere_sdf, position_color, resolution=16, block_size=8, progress=False)
    offset = np.array([391_234.567, 5_819_876.543, 34.21])
    far = trimesh.Trimesh(mesh.vertices * 30.0 + offset, mesh.faces, vertex_colors=mesh.visual.vertex_colors, process=False)
    save_mesh(far, tmp_path / "far.ply")
    save_mesh(mesh, tmp_path / "near.ply")

    assert b"property double x" in (tmp_path / "far.ply").read_bytes()[:400]
    assert b"property float x" in (tmp_path / "near.ply").read_bytes()[:400]
    loaded = trimesh.load(tmp_path / "far.ply", process=False)
    assert np.abs(loaded.vertices - far.vertices).max() < 1e-6
    assert np.array_equal(loaded.faces, far.faces)
    assert np.array_equal(loaded.visual.vertex_colors, far.visual.vertex_colors)
    assert np.abs(far.vertices.astype(np.float32) - far.vertices).max() > 0.05  # what float32 would have lost


def test_save_mesh_writes_more_vertex_properties_after_the_colors(tmp_path):
    mesh = extract_mesh(sphere_sdf, position_color, resolution=16, block_size=8, progress=False)
    flags = (mesh.vertices[:, 2] > 0).astype(np.uint8)  # [v]
    far = trimesh.Trimesh(mesh.vertices + [0, 5_819_876.5, 0], mesh.faces, vertex_colors=mesh.visual.vertex_colors, process=False)
    for name, written in (("near.ply", mesh), ("far.ply", far)):
        save_mesh(written, tmp_path / name, {"seen_by_color": flags})
        header = (tmp_path / name).read_bytes()[:500]
        assert b"property uchar alpha\nproperty uchar seen_by_color\n" in header
        loaded = trimesh.load(tmp_path / name, process=False)
        assert np.array_equal(loaded.metadata["_ply_raw"]["vertex"]["data"]["seen_by_color"], flags)
        assert np.abs(loaded.vertices - written.vertices).max() < 1e-6 * np.abs(written.vertices).max()
        assert np.array_equal(loaded.visual.vertex_colors, written.visual.vertex_colors)
