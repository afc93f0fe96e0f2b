"""VanillaDataManager: dataparser outputs -> batches of rays and their pixels."""

from __future__ import annotations

import functools
from typing import Dict, Tuple

import torch
from torch import Tensor

from cpast_studio.cameras.rays import RayBundle
from cpast_studio.data import load_cache
from cpast_studio.data.batch import BatchKey
from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.data.datamanager_config import VanillaDataManagerConfig
from cpast_studio.data.image_dataset import PixelTable, load_split_images
from cpast_studio.data.pixel_sampler import PixelSampler


def to_device(tensor: Tensor, device: torch.device) -> Tensor:
    """A batch tensor made on the host, on `device`. To a GPU it goes from pinned memory and
    without waiting: the copy is queued like a kernel, and the host goes on."""
    if device.type != "cuda":
        return tensor.to(device)
    return tensor.pin_memory().to(device, non_blocking=True)


class VanillaDataManager:
    def __init__(self, config: VanillaDataManagerConfig, device: torch.device, seed: int = 0, load_eval: bool = True):
        self.config = config
        self.device = device
        self.dataparser = config.dataparser.setup()
        self.train_dataparser_outputs = self.dataparser.get_dataparser_outputs("train")
        # Images are undistorted when loaded, so rays use the pinhole model.
        self.train_cameras = self.train_dataparser_outputs.cameras.without_distortion()
        cache = load_cache.cache_folder(config.dataparser.data) if config.cache_photos else None
        self.train_images = load_split_images(self.train_dataparser_outputs, "Loading train images", cache)
        self.train_pixels = PixelTable.from_images(self.train_images, self.train_dataparser_outputs.image_filenames)
        self.train_is_gray = self._gray_flags(self.train_dataparser_outputs)
        self.train_sampler = PixelSampler(self.train_pixels, config.train_num_rays_per_batch, self.train_is_gray, config.color_ray_share)
        self.generator = torch.Generator().manual_seed(seed)
        self.eval_dataparser_outputs = self.dataparser.get_dataparser_outputs("val") if load_eval else None
        self.eval_cameras = self.eval_images = self.eval_pixels = None
        if self.eval_dataparser_outputs is not None:
            self.eval_cameras = self.eval_dataparser_outputs.cameras.without_distortion()
            self.eval_images = load_split_images(self.eval_dataparser_outputs, "Loading eval images", cache)
            self.eval_pixels = PixelTable.from_images(self.eval_images, self.eval_dataparser_outputs.image_filenames)
            self.eval_is_gray = self._gray_flags(self.eval_dataparser_outputs)

    @staticmethod
    def _gray_flags(outputs) -> Tensor:  # bool [num_images]
        flags = outputs.metadata.get(MetadataKey.IS_GRAY)
        return torch.zeros(len(outputs.image_filenames), dtype=torch.bool) if flags is None else torch.as_tensor(flags)

    def _batch(self, pixels: PixelTable, cameras, is_gray: Tensor, indices: Tensor) -> Tuple[RayBundle, Dict[str, Tensor]]:
        image_index = pixels.image_index(indices)
        ray_bundle = cameras.rays_for_pixels(image_index, pixels.xy(indices, image_index))
        batch = {
            BatchKey.IMAGE: pixels.rgb[indices].float() / 255.0,
            BatchKey.IS_GRAY: is_gray[image_index],
            BatchKey.IMAGE_INDEX: image_index,
        }
        move = functools.partial(to_device, device=self.device)
        return ray_bundle.map(move), {key: move(value) for key, value in batch.items()}

    def next_train(self, step: int) -> Tuple[RayBundle, Dict[str, Tensor]]:
        indices = self.train_sampler.sample_indices(self.generator)
        return self._batch(self.train_pixels, self.train_cameras, self.train_is_gray, indices)

    def next_eval(self, step: int) -> Tuple[RayBundle, Dict[str, Tensor]]:
        indices = torch.randint(0, len(self.eval_pixels), (self.config.eval_num_rays_per_batch,), generator=self.generator)
        return self._batch(self.eval_pixels, self.eval_cameras, self.eval_is_gray, indices)

    def eval_image_batch(self, image_index: int) -> Dict[str, Tensor]:
        """A whole eval photo: image [h, w, 3] float, valid [h, w] bool, is_gray []."""
        image = self.eval_images[image_index]
        return {
            BatchKey.IMAGE: torch.from_numpy(image.rgb).float() / 255.0,
            "valid": torch.from_numpy(image.valid),
            BatchKey.IS_GRAY: self.eval_is_gray[image_index],
        }

    @property
    def num_eval_images(self) -> int:
        return 0 if self.eval_images is None else len(self.eval_images)
