"""Optimizer configs and the per-param-group optimizers of a run (nerfstudio's layout:
TrainerConfig.optimizers = {group: {"optimizer": ..., "scheduler": ...}})."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Dict, List, Optional

from cpast_studio.configs.base_config import InstantiateConfig, Target

if TYPE_CHECKING:  # the configs are read before torch is imported
    import torch


@dataclass
class AdamOptimizerConfig(InstantiateConfig):
    """Adam."""

    _target: Target = "torch.optim:Adam"
    lr: float = 5e-4
    """Learning rate (NeuS: 5e-4)."""
    eps: float = 1e-15
    """Tiny eps keeps Adam's steps meaningful for rarely touched hash-grid entries (instant-ngp)."""
    weight_decay: float = 0.0
    """No weight decay by default."""
    fused: bool = True
    """One kernel for all parameters (4x faster than the loop on 2 CPU cores), and it skips a bad
    step on the device (`found_inf`) instead of the host reading the loss first."""

    def setup(self, params) -> Any:  # type: ignore[override]
        from cpast_studio.configs.base_config import resolve_target

        return resolve_target(self._target)(params, lr=self.lr, eps=self.eps, weight_decay=self.weight_decay, fused=self.fused)


class Optimizers:
    """One optimizer (and optional scheduler) per parameter group."""

    def __init__(self, config: Dict[str, Dict[str, Any]], param_groups: Dict[str, List]):
        self.optimizers = {}
        self.schedulers = {}
        for name, params in param_groups.items():
            if name not in config:
                raise KeyError(f"no optimizer configured for parameter group {name!r}")
            self.optimizers[name] = config[name]["optimizer"].setup(params)
            scheduler: Optional[InstantiateConfig] = config[name].get("scheduler")
            if scheduler is not None:
                self.schedulers[name] = scheduler.setup(self.optimizers[name], config[name]["optimizer"].lr)

    def zero_grad_all(self) -> None:
        for optimizer in self.optimizers.values():
            optimizer.zero_grad(set_to_none=True)

    def optimizer_step_all(self, skip: torch.Tensor, scaler=None) -> None:
        """Step every optimizer, unless `skip` (a device scalar, 1.0 for a bad step) is set. A
        fused optimizer reads it on the device, as GradScaler's `found_inf`; others on the host.
        With a GradScaler, the scaler decides from the gradients alone."""
        for optimizer in self.optimizers.values():
            if scaler is not None:
                scaler.step(optimizer)
            elif getattr(optimizer, "_step_supports_amp_scaling", False):
                optimizer.found_inf = skip
                optimizer.step()
                del optimizer.found_inf
            elif not skip.item():
                optimizer.step()

    def scheduler_step_all(self) -> None:
        for scheduler in self.schedulers.values():
            scheduler.step()

    def learning_rates(self) -> Dict[str, float]:
        return {name: optimizer.param_groups[0]["lr"] for name, optimizer in self.optimizers.items()}

    def state_dict(self) -> Dict[str, Any]:
        return {
            "optimizers": {name: o.state_dict() for name, o in self.optimizers.items()},
            "schedulers": {name: s.state_dict() for name, s in self.schedulers.items()},
        }

    def load_state_dict(self, optimizers_state: Dict[str, Any], schedulers_state: Dict[str, Any]) -> None:
        for name, state in optimizers_state.items():
            self.optimizers[name].load_state_dict(state)
        for name, state in schedulers_state.items():
            self.schedulers[name].load_state_dict(state)
