"""The photo cache: a split's loaded photos are read back from it on the next load, and loaded
again from the file when the photo, its mask or its camera changes."""

import os

import numpy as np
import torch

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.data.dataparsers.base_dataparser import DataparserOutputs, MetadataKey
from cpast_studio.data.image_dataset import load_split_images
from cpast_studio.data.image_io import write_image
from cpast_studio.data.scene_box import SceneBox


def outputs_for(paths, k1=0.0):
    count = len(paths)
    cameras = Cameras(
        camera_to_worlds=torch.eye(4)[:3].expand(count, 3, 4).clone(), fx=torch.full((count,), 30.0), fy=torch.full((count,), 30.0),
        cx=torch.full((count,), 16.0), cy=torch.full((count,), 12.0), width=torch.full((count,), 32), height=torch.full((count,), 24),
        distortion_params=torch.tensor([[k1, 0.0, 0.0, 0.0]] * count),
    )
    return DataparserOutputs(image_filenames=list(paths), cameras=cameras, scene_box=SceneBox(aabb=torch.ones(2, 3)),
                             metadata={MetadataKey.IS_GRAY: torch.zeros(count, dtype=torch.bool)})


def photos(tmp_path, values):
    paths = [tmp_path / "images" / f"p{index}.png" for index in range(len(values))]
    for path, value in zip(paths, values):
        write_image(path, np.full((24, 32, 3), value, np.uint8))
    return paths


def test_photos_are_read_back_from_the_cache_until_they_change(tmp_path):
    paths, cache = photos(tmp_path, [10, 20]), tmp_path / "cache"
    first = load_split_images(outputs_for(paths), "test", cache)
    entries = sorted((cache / "photos").glob("*.npz"))
    assert len(entries) == 2 and [int(image.rgb[0, 0, 0]) for image in first] == [10, 20]
    for entry in entries:  # a cache that says 77: it is what the next load returns
        stored = dict(np.load(entry))
        stored["rgb"][...] = 77
        np.savez(entry, **stored)
    assert [int(image.rgb[0, 0, 0]) for image in load_split_images(outputs_for(paths), "test", cache)] == [77, 77]
    stamp = paths[1].stat().st_mtime_ns
    write_image(paths[1], np.full((24, 32, 3), 30, np.uint8))
    os.utime(paths[1], ns=(stamp + 10**9, stamp + 10**9))
    assert [int(image.rgb[0, 0, 0]) for image in load_split_images(outputs_for(paths), "test", cache)] == [77, 30]
    assert sorted((cache / "photos").glob("*.npz")) == entries  # the changed photo's entry replaced, not added to
    distorted = load_split_images(outputs_for(paths, k1=0.1), "test", cache)  # another camera: loaded again
    assert int(distorted[0].rgb[12, 16, 0]) == 10 and not distorted[0].valid.all()
    assert len(list((cache / "photos").glob("*.npz"))) == 2  # a camera of the same size (SfM run again) replaces too


def test_without_a_cache_nothing_is_written(tmp_path):
    paths = photos(tmp_path, [10])
    image = load_split_images(outputs_for(paths), "test")[0]
    assert image.valid.all() and int(image.rgb[5, 5, 1]) == 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["images"]
