"""Saving and loading a run's config.yml (the whole TrainerConfig, as nerfstudio does)."""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path

import yaml

from cpast_studio.utils.errors import CpastUserError


def save_config(config, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=".config-", suffix=".tmp")
    with os.fdopen(handle, "w", encoding="utf-8") as file:
        file.write(yaml.dump(config))
    os.replace(temporary, path)


def load_config(path: Path):
    """The TrainerConfig of a run; a clear error for a missing or foreign file."""
    path = Path(path)
    if not path.is_file():
        raise CpastUserError(f"{path}: config file not found")
    try:
        config = yaml.load(path.read_text(encoding="utf-8"), Loader=yaml.Loader)
    except Exception as error:  # a file of another version names classes that no longer exist
        first_line = str(error).splitlines()[0] if str(error) else type(error).__name__
        raise CpastUserError(f"{path}: not a config.yml of this cpast version ({first_line})") from error
    from cpast_studio.engine.trainer_config import TrainerConfig

    if not isinstance(config, TrainerConfig):
        raise CpastUserError(f"{path}: not a cpast training config")
    fill_missing_fields(config)
    return config


def fill_missing_fields(config) -> None:
    """Give fields added since the config was written their defaults (yaml restores objects
    without calling __init__), in nested configs and in dicts of configs too."""
    if isinstance(config, dict):
        for value in config.values():
            fill_missing_fields(value)
        return
    if not dataclasses.is_dataclass(config):
        return
    for field in dataclasses.fields(config):
        if field.name not in vars(config):
            if field.default is not dataclasses.MISSING:
                setattr(config, field.name, field.default)
            elif field.default_factory is not dataclasses.MISSING:
                setattr(config, field.name, field.default_factory())
        fill_missing_fields(getattr(config, field.name, None))
