"""Config base classes: dataclasses that know which object they build."""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any, Literal, Optional

from tyro.conf import Suppress

Target = Suppress[Any]
"""What a config builds: a class, or "module:Class" imported only on setup() so that building
configs (and `ns-train --help`) never imports torch. Hidden from the command line."""


def resolve_target(target: Any) -> Any:
    if isinstance(target, str):
        module_name, _, attribute = target.partition(":")
        return getattr(importlib.import_module(module_name), attribute)
    return target


@dataclass
class InstantiateConfig:
    """A config that builds its target: `config.setup(**kwargs) == Target(config, **kwargs)`."""

    _target: Target = None

    def setup(self, **kwargs) -> Any:
        return resolve_target(self._target)(self, **kwargs)


@dataclass
class MachineConfig:
    """Where and how deterministically to run."""

    seed: int = 42
    """Random seed, so CPU runs are reproducible."""
    device_type: Literal["cpu", "cuda", "auto"] = "auto"
    """'auto' takes CUDA when present, else the CPU."""
    num_devices: int = 1
    """Data-parallel processes (GPUs, or CPU processes over gloo); each draws its own rays, so a
    step trains on num_devices x train-num-rays-per-batch rays. Under torchrun its count rules."""
    deterministic: bool = True
    """Deterministic kernels (serial scatter-adds on the CPU), so a fixed seed and a resumed run
    give bit-identical results; costs a few percent of step time."""


@dataclass
class ViewerConfig:
    """Live web viewer (viser)."""

    websocket_port: Optional[int] = None
    """Port of the viser server; None takes 7007, or the next free one."""
    websocket_host: str = "127.0.0.1"
    """Host to bind; 127.0.0.1 keeps the viewer private to this machine."""
    moving_resolution: int = 64
    """Longest side (pixels) of the render while the camera moves: small, so a CPU keeps up."""
    still_resolution: int = 256
    """Longest side of the render once the camera stops (the panel's slider starts here)."""
    refresh_fraction: float = 0.05
    """Re-render an unchanged view as the model trains for at most this share of the time
    (0: only when the view changes), so an idle browser costs training a few percent."""
    max_num_display_points: int = 20000
    """Dense points shown (a random subset), so the page stays fast."""
