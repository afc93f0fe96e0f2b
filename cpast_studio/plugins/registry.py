"""Method and dataparser registries, discovered through entry points as nerfstudio does.

A package registers a method with, in its pyproject.toml:
    [project.entry-points."nerfstudio.method_configs"]
    my-method = "my_package.my_config:my_method"   # a MethodSpecification
"""

from __future__ import annotations

import copy
from dataclasses import dataclass, replace
from importlib.metadata import entry_points
from typing import Any, Dict

METHOD_GROUP = "nerfstudio.method_configs"
DATAPARSER_GROUP = "nerfstudio.dataparser_configs"


@dataclass
class MethodSpecification:
    """A trainable method: its full default TrainerConfig and a one-line description."""

    config: Any  # TrainerConfig
    description: str


@dataclass
class DataParserSpecification:
    """A dataparser: its default config and a one-line description."""

    config: Any  # DataParserConfig
    description: str = ""


def discover_methods() -> Dict[str, MethodSpecification]:
    """All installed methods, keyed by config.method_name; each call gives fresh copies of their
    configs (an entry point loads the same module-level object every time), so a caller may change one."""
    methods = {}
    for entry_point in entry_points(group=METHOD_GROUP):
        specification = entry_point.load()
        if not isinstance(specification, MethodSpecification):
            raise TypeError(f"entry point {entry_point.name} is not a MethodSpecification")
        methods[specification.config.method_name] = replace(specification, config=copy.deepcopy(specification.config))
    return dict(sorted(methods.items()))


def discover_dataparsers() -> Dict[str, DataParserSpecification]:
    """All installed dataparsers, keyed by entry-point name."""
    parsers = {}
    for entry_point in entry_points(group=DATAPARSER_GROUP):
        specification = entry_point.load()
        if not isinstance(specification, DataParserSpecification):
            raise TypeError(f"entry point {entry_point.name} is not a DataParserSpecification")
        parsers[entry_point.name] = specification
    return dict(sorted(parsers.items()))
