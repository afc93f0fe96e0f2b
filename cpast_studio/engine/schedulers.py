"""Learning-rate schedules."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from cpast_studio.configs.base_config import InstantiateConfig, Target


@dataclass
class CosineDecaySchedulerConfig(InstantiateConfig):
    """Linear warm-up, then cosine decay to `learning_rate_alpha` x lr (NeuS's schedule)."""

    _target: Target = None
    warm_up_end: int = 500
    """Steps of linear warm-up (NeuS: 5000 of 300k; short runs need less)."""
    learning_rate_alpha: float = 0.05
    """Final fraction of the learning rate (NeuS: 0.05)."""
    max_steps: int = 100000
    """Steps of the whole schedule, normally the run's max_num_iterations."""

    def setup(self, optimizer, lr_init: float) -> Any:  # type: ignore[override]
        from torch.optim.lr_scheduler import LambdaLR

        return LambdaLR(optimizer, lr_lambda=self.factor)

    def factor(self, step: int) -> float:
        if step < self.warm_up_end:
            return (step + 1) / self.warm_up_end
        progress = min(1.0, (step - self.warm_up_end) / max(1, self.max_steps - self.warm_up_end))
        alpha = self.learning_rate_alpha
        return (math.cos(math.pi * progress) + 1.0) * 0.5 * (1 - alpha) + alpha
