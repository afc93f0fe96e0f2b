"""The parts of the dense stereo on tiny inputs: COLMAP's array files, source photos and depth
ranges from the tracks, the starting planes from sparse points, the plane-support filter, and
the photo-consistency cost of no hypotheses."""

import numpy as np
import pytest
import torch

from cpast_dataparser.process_data.mvs import neighbours
from cpast_dataparser.process_data.mvs.colmap_arrays import read_array, write_array
from cpast_dataparser.process_data.mvs.patch_match import DepthNormalMap
from cpast_dataparser.process_data.mvs.photo_consistency import CostOptions, PhotoConsistency
from cpast_dataparser.process_data.mvs.plane_support_filter import keep_supported_depths, plane_support
from cpast_dataparser.process_data.mvs.sparse_prior import planes_from_points
from cpast_dataparser.process_data.mvs.views import StereoView, ViewImage
from cpast_studio.utils.errors import CpastUserError


def colmap_read_array(path):
    """COLMAP's scripts/python/read_write_dense.py reading: header, then Fortran order (w, h, c)."""
    data = path.read_bytes()
    header_end = [i for i, byte in enumerate(data) if byte == ord("&")][2] + 1
    width, height, channels = (int(v) for v in data[:header_end].decode().split("&")[:3])
    array = np.frombuffer(data[header_end:], np.float32).reshape((width, height, channels), order="F")
    return np.transpose(array, (1, 0, 2)).squeeze()


@pytest.mark.parametrize("shape", [(3, 5), (4, 2, 3)])
def test_arrays_are_colmaps_format(tmp_path, shape):
    array = np.arange(np.prod(shape), dtype=np.float32).reshape(shape) / 7
    path = tmp_path / "depth_maps" / "photo é.png.geometric.bin"
    write_array(path, array)
    assert path.read_bytes().startswith(f"{shape[1]}&{shape[0]}&{shape[2] if len(shape) == 3 else 1}&".encode())
    assert np.array_equal(colmap_read_array(path), array)
    assert np.array_equal(read_array(path), array)


def test_a_truncated_array_names_the_file(tmp_path):
    path = tmp_path / "a.bin"
    write_array(path, np.zeros((4, 4)))
    path.write_bytes(path.read_bytes()[:-4])
    with pytest.raises(CpastUserError, match="a.bin: truncated or malformed COLMAP array"):
        read_array(path)


def test_sources_rank_by_shared_points_and_skip_too_close_viewpoints():
    centers = np.array([[0.0, 0, 0], [1, 0, 0], [0.001, 0, 0], [0, 1, 0]])  # view 2 sits on view 0
    points = np.array([[0.0, 0, 10]] * 5)
    seen_by = [[0, 1, 2, 3], [0, 1, 2, 3], [0, 1, 2], [0, 2, 3], [0, 2]]
    tracks = neighbours.Tracks(points, np.repeat(np.arange(5), [len(s) for s in seen_by]), np.concatenate(seen_by))
    sources = neighbours.source_views(tracks, centers, max_sources=3, min_triangulation_angle=1.0)
    assert sources[0] == [1, 3]  # view 2 shares the most with 0, but from 0.006 degrees
    assert sources[2] == [1, 3]
    assert neighbours.source_views(tracks, centers, max_sources=1, min_triangulation_angle=1.0)[0] == [1]


def test_depth_range_is_colmaps_percentiles_stretched():
    depths = np.linspace(10, 20, 101)
    tracks = neighbours.Tracks(np.c_[np.zeros((101, 2)), depths], np.arange(101), np.zeros(101, dtype=np.int64))
    low, high = neighbours.depth_ranges(tracks, np.eye(3, 4)[None])[0]
    assert low == pytest.approx(10.1 * 0.75) and high == pytest.approx(19.9 * 1.25)


def test_sparse_points_on_a_plane_give_its_depth_and_normal():
    view = StereoView("a.png", 40, 30, np.array([[50.0, 0, 20], [0, 50, 15], [0, 0, 1]]), np.eye(3, 4))
    rng = np.random.default_rng(0)
    xy = rng.uniform(-1, 1, (30, 2))
    points = np.c_[xy, 5 + 0.5 * xy[:, 0]]  # the plane z = 5 + x / 2
    prior = planes_from_points(view, points, torch.device("cpu"))
    rows, columns = np.nonzero(prior.depth.numpy() > 0)
    assert len(rows) > 300
    x = (columns + 0.5 - 20) / 50  # ray (x, y, 1) meets z = 5 + z x / 2 at z = 5 / (1 - x / 2)
    assert np.allclose(prior.depth.numpy()[rows, columns], 5 / (1 - x / 2), rtol=1e-5)
    normal = np.array([0.5, 0.0, -1.0]) / np.linalg.norm([0.5, 0.0, -1.0])  # towards the camera
    assert np.allclose(prior.normal.numpy()[rows, columns], normal, atol=1e-5)


def slanted_wall_with_scattered_depths(seed=0):
    """A 60 x 80 pinhole view (f = 80) of a plane turned 50 degrees from the view axis, and 200
    pixels of the wall's top half given a random depth and normal, as PatchMatch leaves in the sky."""
    height, width, focal = 60, 80, 80.0
    rows, columns = torch.meshgrid(torch.arange(height) + 0.5, torch.arange(width) + 0.5, indexing="ij")
    rays = torch.stack([(columns - width / 2) / focal, (rows - height / 2) / focal, torch.ones_like(rows)], dim=2)  # [H, W, 3]
    normal = torch.tensor([np.sin(np.radians(50)), 0.0, -np.cos(np.radians(50))], dtype=torch.float32)
    depth = 10.0 * normal[2] / (rays @ normal)  # the plane n . X = -10 cos(50): depth 10 at the centre, 6-25 across
    generator = torch.Generator().manual_seed(seed)
    scattered = torch.randperm(height // 2 * width, generator=generator)[:200]
    depth.view(-1)[scattered] = 5.0 + 20.0 * torch.rand(200, generator=generator)
    normals = normal.expand(height, width, 3).clone()
    random_normals = torch.nn.functional.normalize(torch.randn(200, 3, generator=generator), dim=1)
    normals.view(-1, 3)[scattered] = random_normals * -random_normals[:, 2:].sign()  # towards the camera
    return DepthNormalMap(depth, normals, torch.zeros(height, width)), rays, scattered


def test_plane_support_keeps_a_slanted_wall_and_drops_scattered_depths():
    maps, rays, scattered = slanted_wall_with_scattered_depths()
    support = plane_support(maps, rays, radius=2, max_relative_error=0.01)
    wall = torch.ones(maps.depth.shape, dtype=torch.bool)
    wall.view(-1)[scattered] = False
    wall[:2] = wall[-2:] = False  # the border's windows reach outside the photo
    wall[:, :2] = wall[:, -2:] = False
    assert support[wall].float().median() >= 22  # of 24: the depth changes 4x across the wall, its plane holds
    kept = keep_supported_depths(maps, rays, min_support=12)
    assert (kept.depth.view(-1)[scattered] == 0).float().mean() > 0.95
    assert (kept.depth[wall] > 0).float().mean() > 0.99
    dropped = kept.depth == 0
    assert torch.all(kept.normal[dropped] == 0) and torch.all(torch.isinf(kept.cost[dropped]))
    assert torch.equal(keep_supported_depths(maps, rays, min_support=0).depth, maps.depth)


@pytest.mark.parametrize("with_source_depths", [False, True])
def test_no_hypotheses_cost_nothing_and_do_not_fail(with_source_depths):
    """A PatchMatch round can leave no pixel to score (a photo whose depth range its sparse points
    barely span); the cost of nothing is empty, not an error."""
    intrinsics = np.array([[40.0, 0, 16], [0, 40.0, 12], [0, 0, 1]])
    images = [ViewImage(StereoView(name, 32, 24, intrinsics, np.c_[np.eye(3), [shift, 0.0, 0.0]]),
                        torch.rand(24, 32, generator=torch.Generator().manual_seed(index)), torch.ones(24, 32, dtype=torch.bool))
              for index, (name, shift) in enumerate((("reference", 0.0), ("source", -0.2)))]
    depths = [torch.ones(24, 32)] if with_source_depths else None
    consistency = PhotoConsistency(images[0], images[1:], CostOptions(2, 1, 0.2, 1, 0.3, 3.0), depths)
    none = torch.zeros(0, dtype=torch.long)
    assert consistency.cost(none, torch.zeros(0), torch.zeros(0, 3)).shape == (0,)
    some = consistency.cost(torch.tensor([12 * 32 + 16]), torch.ones(1), torch.tensor([[0.0, 0.0, -1.0]]))
    assert some.shape == (1,) and torch.isfinite(some).all()
