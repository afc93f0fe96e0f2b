"""The load cache in <data>/cpast_cache: gray flags and dense per-image lists are read back on
the next parse, and computed again when their files change."""

import json
import os

import numpy as np

from colmap_scene import make_dataset
from cpast_dataparser.colmap_dataparser_config import ColmapDataParserConfig
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.image_io import write_image
from cpast_studio.data.load_cache import cache_folder
from test_dataparser_points_and_masks import DENSE_NAMES, write_dense


def parse(root, **options):
    return ColmapDataParserConfig(data=root, **options).setup().get_dataparser_outputs("train")


def rewrite(path, pixels):
    """New content and a later modification time (same-second writes keep mtime_ns apart too)."""
    stamp = path.stat().st_mtime_ns
    write_image(path, pixels)
    os.utime(path, ns=(stamp + 10**9, stamp + 10**9))


def test_gray_flags_are_read_back_until_their_photo_changes(tmp_path):
    root, *_ = make_dataset(tmp_path)  # color photos
    assert not parse(root).metadata[MetadataKey.IS_GRAY].any()
    flags_path = cache_folder(root) / "gray_flags.json"
    cached = json.loads(flags_path.read_text())
    flags_path.write_text(json.dumps({key: True for key in cached}))  # a cache that says gray: it is what is read
    assert parse(root).metadata[MetadataKey.IS_GRAY].all()
    outputs = parse(root)
    rewrite(outputs.image_filenames[2], np.random.default_rng(0).integers(0, 256, (30, 40, 3), dtype=np.uint8))
    assert parse(root).metadata[MetadataKey.IS_GRAY].tolist() == [True, True, False, True, True, True]  # detected again
    assert not parse(root, cache=False).metadata[MetadataKey.IS_GRAY].any()


def test_dense_lists_are_read_back_until_the_vis_file_changes(tmp_path):
    root, *_ = make_dataset(tmp_path)
    positions = np.random.default_rng(3).normal(0, 1, (5, 3))
    write_dense(root, [[0], [3], [3, 6], [], [0, 6]], positions)
    first = parse(root).metadata[MetadataKey.DENSE_POINTS]
    assert len(list(cache_folder(root).glob("vis_*.npz"))) == 1
    again = parse(root).metadata[MetadataKey.DENSE_POINTS]
    assert again.offsets.tolist() == first.offsets.tolist() and again.point_indices.tolist() == first.point_indices.tolist()
    stamp = (root / "dense" / "fused.ply.vis").stat().st_mtime_ns
    write_dense(root, [[0], [0], [0], [0], [0]], positions)  # every point seen by DENSE_NAMES[0] only
    os.utime(root / "dense" / "fused.ply.vis", ns=(stamp + 10**9, stamp + 10**9))
    changed = parse(root).metadata[MetadataKey.DENSE_POINTS]
    image = [path.name for path in parse(root).image_filenames].index(DENSE_NAMES[0])
    assert changed.indices_visible_from(image).tolist() == [0, 1, 2, 3, 4]
    assert len(list(cache_folder(root).glob("vis_*.npz"))) == 1  # the new lists replaced the old ones
