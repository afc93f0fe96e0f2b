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
