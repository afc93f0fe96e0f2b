"""The random streams a training process draws from, as checkpoints keep them: the CPU's default
generator, the pixel sampler's generator and, on a GPU, the device's default generator (the
samplers and losses draw on the model's device). Restored, a resumed run repeats an
uninterrupted one."""

from __future__ import annotations

from typing import Any, Dict

import torch


def capture(sampler: torch.Generator, device: torch.device) -> Dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "sampler": sampler.get_state()}
    if device.type == "cuda":
        state["cuda"] = torch.cuda.get_rng_state(device)
    return state


def restore(state: Dict[str, Any], sampler: torch.Generator, device: torch.device) -> None:
    torch.set_rng_state(state["torch"].cpu())
    sampler.set_state(state["sampler"].cpu())
    if device.type == "cuda" and "cuda" in state:
        torch.cuda.set_rng_state(state["cuda"].cpu(), device)


def reseed(seed: int, sampler: torch.Generator) -> None:
    """New streams (a replica the checkpoint holds no streams of); torch.manual_seed seeds the GPUs too."""
    torch.manual_seed(seed)
    sampler.manual_seed(seed)
