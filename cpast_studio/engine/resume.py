"""--resume: the newest run of a method on a data folder under the output folder (torch-free)."""

from __future__ import annotations

from pathlib import Path
from typing import Optional

from cpast_studio.utils.config_io import load_config
from cpast_studio.utils.errors import CpastUserError


def find_run_to_resume(config) -> Optional[Path]:
    """The run folder, beside the one `config` would make, that trained the same data and holds
    the most recently written checkpoint; None when there is none."""
    method_folder = config.get_base_dir().parent  # {output_dir}/{experiment_name}/{method_name}
    if not method_folder.is_dir():
        return None
    candidates = []
    for run in method_folder.iterdir():
        checkpoints = list((run / "nerfstudio_models").glob("step-*.ckpt"))
        if checkpoints and _trained_on(run / "config.yml", Path(config.data)):
            candidates.append((max(path.stat().st_mtime for path in checkpoints), run.name, run))
    return max(candidates)[2] if candidates else None


def _trained_on(config_file: Path, data: Path) -> bool:
    try:
        saved = load_config(config_file)
    except CpastUserError:  # no config.yml, or one of another version: not a run to continue
        return False
    return saved.data is not None and Path(saved.data).resolve() == data.resolve()
