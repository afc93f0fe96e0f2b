"""Model base: what every method implements (nerfstudio's Model interface)."""

from __future__ import annotations

from typing import Any, Callable, Dict, List, Optional, Tuple

import torch
from torch import Tensor, nn

from cpast_studio.cameras.cameras import Cameras
from cpast_studio.cameras.rays import RayBundle
from cpast_studio.data.scene_box import SceneBox
from cpast_studio.engine.callbacks import TrainingCallback, TrainingCallbackAttributes
from cpast_studio.models.base_model_config import ModelConfig


class Model(nn.Module):
    """A method's model. Subclasses build their modules in `populate_modules`."""

    config: ModelConfig

    def __init__(self, config: ModelConfig, scene_box: SceneBox, num_train_data: int, metadata: Optional[Dict[str, Any]] = None, **kwargs):
        super().__init__()
        self.config = config
        self.scene_box = scene_box
        self.num_train_data = num_train_data
        self.metadata = metadata or {}
        self.kwargs = kwargs
        self.register_buffer("_device_marker", torch.empty(0), persistent=False)
        self.populate_modules()

    @property
    def device(self) -> torch.device:
        return self._device_marker.device

    def populate_modules(self) -> None:
        """Build fields, samplers, renderers and losses."""

    def get_param_groups(self) -> Dict[str, List[nn.Parameter]]:
        """Parameters by optimizer group name (the keys of TrainerConfig.optimizers)."""
        raise NotImplementedError

    def get_training_callbacks(self, attributes: TrainingCallbackAttributes) -> List[TrainingCallback]:
        return []

    def get_outputs(self, ray_bundle: RayBundle) -> Dict[str, Tensor]:
        raise NotImplementedError

    def forward(self, ray_bundle: RayBundle) -> Dict[str, Tensor]:
        return self.get_outputs(ray_bundle)

    def get_metrics_dict(self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]) -> Dict[str, Tensor]:
        return {}

    def get_loss_dict(self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor], metrics_dict: Optional[Dict[str, Tensor]] = None) -> Dict[str, Tensor]:
        raise NotImplementedError

    @torch.no_grad()
    def get_outputs_for_camera_ray_bundle(self, ray_bundle: RayBundle) -> Dict[str, Tensor]:
        """Outputs for many rays, in chunks of `eval_num_rays_per_chunk`: [num_rays, ...]."""
        chunks: Dict[str, List[Tensor]] = {}
        size = self.config.eval_num_rays_per_chunk
        for start in range(0, len(ray_bundle), size):
            outputs = self.get_outputs(ray_bundle[start : start + size].to(self.device))
            for name, value in outputs.items():
                if isinstance(value, Tensor) and value.shape[:1] == (min(size, len(ray_bundle) - start),):
                    chunks.setdefault(name, []).append(value.detach())
        return {name: torch.cat(values) for name, values in chunks.items()}

    @torch.no_grad()
    def get_outputs_for_camera(self, cameras: Cameras, camera_index: int) -> Dict[str, Tensor]:
        """Render one camera: each output as an image [height, width, channels]."""
        height, width = int(cameras.height[camera_index]), int(cameras.width[camera_index])
        outputs = self.get_outputs_for_camera_ray_bundle(cameras.rays_for_image(camera_index))
        return {name: value.reshape(height, width, -1) for name, value in outputs.items()}

    def get_image_metrics_and_images(self, outputs: Dict[str, Tensor], batch: Dict[str, Tensor]) -> Tuple[Dict[str, float], Dict[str, Tensor]]:
        """Metrics and images comparing a rendered image with the photo."""
        return {}, {}

    def surface_functions(self) -> Optional[Tuple[Callable[[Tensor], Tensor], Callable[[Tensor], Tensor]]]:
        """For surface models: (sdf of positions [n, 3] -> [n, 1], rgb of positions -> [n, 3])."""
        return None
