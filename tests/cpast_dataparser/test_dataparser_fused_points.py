"""fused.ply (header-driven PLY reader) and fused.ply.vis parsing, with their error cases."""


import numpy as np
import pytest

from colmap_scene import ply_bytes, vis_bytes
from cpast_dataparser.fused_points import read_fused_ply, read_visibility
from cpast_studio.utils.errors import CpastUserError

RNG = np.random.default_rng(0)
POSITIONS = RNG.normal(0, 1, (50, 3)).astype(np.float32).astype(np.float64)
COLORS = RNG.integers(0, 256, (50, 3)).astype(np.uint8)


@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
@pytest.mark.parametrize("order", [None, [6, 7, 8, 3, 4, 5, 2, 0, 1]], ids=["colmap_order", "shuffled"])
def test_ply_formats_and_property_orders(tmp_path, fmt, order):
    path = tmp_path / "fused.ply"
    path.write_bytes(ply_bytes(POSITIONS, COLORS, fmt, order))
    points = read_fused_ply(path)
    np.testing.assert_allclose(points.positions, POSITIONS, atol=1e-6)
    assert np.array_equal(points.colors, COLORS)


def test_ply_double_coordinates_without_colors(tmp_path):
    header = b"ply\nformat binary_little_endian 1.0\nelement vertex 2\nproperty double x\nproperty double y\nproperty double z\nend_header\n"
    path = tmp_path / "p.ply"
    path.write_bytes(header + np.array([[1, 2, 3], [4, 5, 6]], "<f8").tobytes())
    points = read_fused_ply(path)
    assert points.positions.tolist() == [[1, 2, 3], [4, 5, 6]] and points.colors.shape == (2, 3)


@pytest.mark.parametrize("problem", ["nan", "inf", "truncated", "not_ply"])
def test_ply_errors_name_the_file(tmp_path, problem):
    positions = POSITIONS.copy()
    if problem in ("nan", "inf"):
        positions[7, 1] = np.nan if problem == "nan" else np.inf
    content = ply_bytes(positions, COLORS)
    content = content[:-10] if problem == "truncated" else content
    content = b"solid stl\n" + content if problem == "not_ply" else content
    path = tmp_path / "fused.ply"
    path.write_bytes(content)
    with pytest.raises(CpastUserError, match="fused.ply"):
        read_fused_ply(path)


def lists(visibility):
    """Each image's list of points, as Python lists."""
    offsets, indices = visibility.offsets.tolist(), visibility.point_indices.tolist()
    return [indices[a:b] for a, b in zip(offsets[:-1], offsets[1:])]


def test_vis_parsing(tmp_path):
    visible = [[0, 2], [], [1], [2, 1, 0]]
    path = tmp_path / "fused.ply.vis"
    path.write_bytes(vis_bytes(visible))
    visibility = read_visibility(path, num_points=4, num_images=3)
    assert lists(visibility) == [[0, 3], [2, 3], [0, 3]]  # image 0 sees points 0 and 3, ...
    assert visibility.point_indices.dtype == np.int32 and visibility.offsets.dtype == np.int64


@pytest.mark.parametrize("chunk_words", [1, 2, 3, 5, 1000])
def test_vis_read_in_chunks_gives_the_same_lists(tmp_path, chunk_words):
    rng = np.random.default_rng(2)
    visible = [sorted(rng.choice(6, rng.integers(0, 5), replace=False).tolist()) for _ in range(40)]
    path = tmp_path / "fused.ply.vis"
    path.write_bytes(vis_bytes(visible))
    expected = [[p for p, images in enumerate(visible) if image in images] for image in range(6)]
    assert lists(read_visibility(path, 40, 6, chunk_words=chunk_words)) == expected


def test_vis_lists_longer_than_the_cap_keep_every_kth_point(tmp_path, capsys):
    path = tmp_path / "fused.ply.vis"
    path.write_bytes(vis_bytes([[0, 1]] * 10 + [[1]] * 2))  # image 0: 10 points, image 1: 12
    visibility = read_visibility(path, 12, 2, max_points_per_image=3, chunk_words=7)
    assert lists(visibility) == [[0, 4, 8], [0, 4, 8]]  # every 4th (ceil(10 / 3), ceil(12 / 3))
    assert "2 image(s) list more than 3 points" in capsys.readouterr().err
    assert lists(read_visibility(path, 12, 2, max_points_per_image=12)) == [list(range(10)), list(range(12))]


def test_vis_point_listed_twice_for_an_image_counts_once(tmp_path):
    path = tmp_path / "fused.ply.vis"
    path.write_bytes(vis_bytes([[1, 1, 0], [1]]))
    assert lists(read_visibility(path, 2, 2)) == [[0], [0, 1]]


@pytest.mark.parametrize(
    "content, num_points, message",
    [
        (vis_bytes([[0, 1], [1]])[:-4], 2, "truncated"),  # last index cut off
        (vis_bytes([[0, 1], [1]])[:-2], 2, "truncated"),  # not a whole word
        (vis_bytes([[0, 1], [1]])[:5], 2, "truncated"),  # not even the count
        (vis_bytes([[0, 1], [1]]), 3, "PLY"),  # count mismatches the PLY
        (vis_bytes([[0, 1], [1]]) + b"\0\0\0\0", 2, "extra"),
        (vis_bytes([[0, 7]]), 1, "out of range"),
    ],
    ids=["cut_index", "cut_word", "no_header", "count_mismatch", "extra_words", "index_out_of_range"],
)
def test_vis_errors_name_the_file(tmp_path, content, num_points, message):
    path = tmp_path / "fused.ply.vis"
    path.write_bytes(content)
    with pytest.raises(CpastUserError, match=f"fused.ply.vis.*{message}"):
        read_visibility(path, num_points=num_points, num_images=3)


def test_vis_of_a_million_points_in_chunks(tmp_path):  # its speed: benchmarks, not a timed test
    rng = np.random.default_rng(1)
    num_points = 1_000_000
    counts = rng.integers(1, 8, num_points).astype(np.uint32)
    point_of_index = np.repeat(np.arange(num_points), counts)  # [num_indices]
    rank = np.arange(len(point_of_index)) - np.repeat(np.cumsum(counts) - counts, counts)  # k-th image of its point
    indices = ((rng.integers(0, 300, num_points)[point_of_index] + 37 * rank) % 300).astype(np.uint32)  # distinct per point
    words = np.empty(num_points + len(indices), np.uint32)
    count_positions = np.concatenate([[0], np.cumsum(counts[:-1].astype(np.int64) + 1)])
    is_index = np.ones(len(words), bool)
    is_index[count_positions] = False
    words[count_positions], words[is_index] = counts, indices
    path = tmp_path / "big.vis"
    path.write_bytes(np.uint64(num_points).tobytes() + words.tobytes())
    visibility = read_visibility(path, num_points, 300, chunk_words=1 << 20)  # a few chunks
    assert np.array_equal(np.diff(visibility.offsets), np.bincount(indices, minlength=300))
    assert np.array_equal(np.bincount(visibility.point_indices, minlength=num_points), counts)
    image = 123  # its list: the points that list it, in order
    first, end = visibility.offsets[image], visibility.offsets[image + 1]
    assert np.array_equal(visibility.point_indices[first:end], point_of_index[indices == image])
