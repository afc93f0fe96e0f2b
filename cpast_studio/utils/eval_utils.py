"""eval_setup: a trained pipeline from a run's config.yml and its latest checkpoint."""

from __future__ import annotations

from pathlib import Path
from typing import Optional, Tuple

from cpast_studio.utils.config_io import load_config


def eval_setup(config_path: Path, load_step: Optional[int] = None, device_type: Optional[str] = None) -> Tuple[object, object, int]:
    """(config, pipeline in eval mode, checkpoint step). Checkpoints are looked up beside the
    config, so a run folder may be moved."""
    from cpast_studio.engine.checkpoints import find_checkpoint, load_checkpoint
    from cpast_studio.engine.distributed import select_device

    config_path = Path(config_path)
    config = load_config(config_path)
    device = select_device(device_type or config.machine.device_type)
    pipeline = config.pipeline.setup(device=device, seed=config.machine.seed, load_eval=True)
    payload = load_checkpoint(find_checkpoint(config_path.parent / "nerfstudio_models", load_step), device)
    pipeline.load_state_dict(payload["pipeline"])
    pipeline.eval()
    return config, pipeline, int(payload["step"])
