"""The datamanager's pixel table and sampler: masked pixels are never drawn."""

import numpy as np
import pytest
import torch

from cpast_studio.data.image_dataset import LoadedImage, PixelTable
from cpast_studio.data.pixel_sampler import PixelSampler
from cpast_studio.utils.errors import CpastUserError


def _image(height, width, masked_rows, value):
    rgb = np.full((height, width, 3), value, dtype=np.uint8)
    valid = np.ones((height, width), dtype=bool)
    valid[masked_rows] = False
    rgb[~valid] = 255  # masked pixels carry a value that must never show up in a batch
    return LoadedImage(rgb=rgb, valid=valid)


def test_masked_pixels_are_never_sampled(tmp_path):
    images = [_image(6, 5, slice(0, 3), 10), _image(4, 7, slice(1, 2), 20)]
    table = PixelTable.from_images(images, [tmp_path / "a.png", tmp_path / "b.png"])
    assert len(table) == 3 * 5 + 3 * 7
    sampler = PixelSampler(table, num_rays_per_batch=4096, is_gray=torch.tensor([False, False]))
    indices = sampler.sample_indices(torch.Generator().manual_seed(0))
    assert not torch.any(table.rgb[indices] == 255)
    first = table.image_index(indices) == 0
    assert torch.all(table.xy(indices, table.image_index(indices))[first][:, 1] >= 3.5)  # rows 0-2 of image 0 are masked
    second = ~first
    assert not torch.any(table.xy(indices, table.image_index(indices))[second][:, 1] == 1.5)  # row 1 of image 1 is masked
    assert first.any() and second.any()


def test_pixel_centers_follow_colmap_convention(tmp_path):
    table = PixelTable.from_images([_image(2, 3, slice(0, 0), 0)], [tmp_path / "a.png"])
    assert table.xy(torch.tensor([0]), torch.tensor([0]))[0].tolist() == [0.5, 0.5]
    assert table.xy(torch.tensor([len(table) - 1]), torch.tensor([0]))[0].tolist() == [2.5, 1.5]


def test_color_ray_share_draws_that_much_of_each_batch_from_the_color_photos(tmp_path):
    images = [_image(10, 10, slice(0, 0), 10), _image(10, 10, slice(0, 0), 20), _image(10, 10, slice(0, 0), 30), _image(2, 2, slice(0, 0), 40)]
    table = PixelTable.from_images(images, [tmp_path / f"{name}.png" for name in "abcd"])
    is_gray = torch.tensor([True, True, True, False])  # one small color photo: 4 of 304 pixels
    generator = torch.Generator().manual_seed(0)
    uniform = PixelSampler(table, 1000, is_gray).sample_indices(generator)
    assert (table.image_index(uniform) == 3).float().mean() < 0.05
    shared = PixelSampler(table, 1000, is_gray, color_ray_share=0.25).sample_indices(generator)
    assert shared.shape == (1000,) and 0.25 <= (table.image_index(shared) == 3).float().mean() < 0.3
    assert (table.image_index(shared) != 3).sum() > 600  # the rest still covers the gray photos
    all_gray = PixelSampler(table, 1000, torch.ones(4, dtype=torch.bool), color_ray_share=0.25)
    assert all_gray.num_color_rays == 0  # no color photo: uniform
    with pytest.raises(CpastUserError, match="color-ray-share 1.5: must lie between 0 and 1"):
        PixelSampler(table, 1000, is_gray, color_ray_share=1.5)


def test_each_row_holds_its_photos_pixel_at_its_xy(tmp_path):
    rng = np.random.default_rng(0)
    images = [LoadedImage(rng.integers(0, 256, (h, w, 3), dtype=np.uint8), rng.random((h, w)) > 0.3) for h, w in [(5, 7), (6, 4), (3, 3)]]
    table = PixelTable.from_images(images, [tmp_path / f"{name}.png" for name in "abc"])
    assert table.pixel.dtype == torch.int32 and table.rgb.dtype == torch.uint8 and len(table) == sum(i.valid.sum() for i in images)
    rows = torch.arange(len(table))
    image_index = table.image_index(rows)
    xy = (table.xy(rows, image_index) - 0.5).long()
    for row in range(len(table)):
        image = images[image_index[row]]
        x, y = xy[row].tolist()
        assert image.valid[y, x] and table.rgb[row].tolist() == image.rgb[y, x].tolist()


def test_color_rays_come_from_every_color_photo_and_only_from_them(tmp_path):
    images = [_image(4, 4, slice(0, 0), value) for value in (10, 20, 30, 40)]
    table = PixelTable.from_images(images, [tmp_path / f"{name}.png" for name in "abcd"])
    sampler = PixelSampler(table, 400, torch.tensor([True, False, True, False]), color_ray_share=1.0)
    drawn = table.image_index(sampler.sample_indices(torch.Generator().manual_seed(0)))
    assert set(drawn.tolist()) == {1, 3}
