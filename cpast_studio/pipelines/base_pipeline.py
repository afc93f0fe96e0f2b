"""VanillaPipeline: one training or evaluation step from datamanager to model to losses."""

from __future__ import annotations

from typing import Dict, List, Tuple

import torch
from torch import Tensor, nn

from cpast_studio.data.dataparsers.base_dataparser import MetadataKey
from cpast_studio.engine.callbacks import TrainingCallback, TrainingCallbackAttributes
from cpast_studio.pipelines.base_pipeline_config import VanillaPipelineConfig


class VanillaPipeline(nn.Module):
    def __init__(self, config: VanillaPipelineConfig, device: torch.device, seed: int = 0, load_eval: bool = True):
        super().__init__()
        self.config = config
        self.datamanager = config.datamanager.setup(device=device, seed=seed, load_eval=load_eval)
        outputs = self.datamanager.train_dataparser_outputs
        self._model = config.model.setup(
            scene_box=outputs.scene_box,
            num_train_data=len(outputs.image_filenames),
            metadata={MetadataKey.CAMERA_TO_WORLDS: outputs.cameras.camera_to_worlds, **outputs.metadata},
        )
        self._model.to(device)

    @property
    def model(self):
        return self._model

    @property
    def device(self) -> torch.device:
        return self._model.device

    def get_train_loss_dict(self, step: int) -> Tuple[Dict[str, Tensor], Dict[str, Tensor], Dict[str, Tensor]]:
        ray_bundle, batch = self.datamanager.next_train(step)
        outputs = self._model(ray_bundle)
        metrics = self._model.get_metrics_dict(outputs, batch)
        losses = self._model.get_loss_dict(outputs, batch, metrics)
        return outputs, losses, metrics

    @torch.no_grad()
    def get_eval_loss_dict(self, step: int):
        self.eval()
        ray_bundle, batch = self.datamanager.next_eval(step)
        outputs = self._model(ray_bundle)
        metrics = self._model.get_metrics_dict(outputs, batch)
        losses = self._model.get_loss_dict(outputs, batch, metrics)
        self.train()
        return outputs, losses, metrics

    @torch.no_grad()
    def get_eval_image_metrics_and_images(self, image_index: int):
        """Render one eval photo and compare (masked pixels excluded)."""
        self.eval()
        outputs = self._model.get_outputs_for_camera(self.datamanager.eval_cameras, image_index)
        batch = {key: value.to(self.device) for key, value in self.datamanager.eval_image_batch(image_index).items()}
        metrics, images = self._model.get_image_metrics_and_images(outputs, batch)
        self.train()
        return metrics, images

    @torch.no_grad()
    def get_average_eval_image_metrics(self) -> Dict[str, float]:
        totals: Dict[str, float] = {}
        count = self.datamanager.num_eval_images
        for index in range(count):
            metrics, _ = self.get_eval_image_metrics_and_images(index)
            for name, value in metrics.items():
                totals[name] = totals.get(name, 0.0) + value / count
        return totals

    def get_param_groups(self) -> Dict[str, List[nn.Parameter]]:
        return self._model.get_param_groups()

    def get_training_callbacks(self, attributes: TrainingCallbackAttributes) -> List[TrainingCallback]:
        return self._model.get_training_callbacks(attributes)
