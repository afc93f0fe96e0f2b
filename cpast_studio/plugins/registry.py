"""Method and dataparser registries, discovered through entry points as nerfstudio does.

A package registers a method with, in its pyproject.toml:
    [project.entry-points."nerfstudio.method_configs"]
    my-method = "my_package.my_config:my_method"   # a MethodSpecification

The groups are nerfstudio's, so nerfstudio's plugins may sit in them too: discovery skips what is
not a cpast specification, with one warning line, and does not even import a plugin whose
distribution requires nerfstudio and not cpast (that would import nerfstudio).
"""

from __future__ import annotations

import copy
import re
import sys
from dataclasses import dataclass, replace
from importlib.metadata import EntryPoint, entry_points
from typing import Any, Dict, List, Tuple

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
    """All installed cpast methods, keyed by config.method_name; each call gives fresh copies of
    their configs (an entry point loads the same module-level object every time), so a caller may
    change one."""
    methods = {}
    for _, specification in _specifications(METHOD_GROUP, MethodSpecification):
        methods[specification.config.method_name] = replace(specification, config=copy.deepcopy(specification.config))
    return dict(sorted(methods.items()))


def discover_dataparsers() -> Dict[str, DataParserSpecification]:
    """All installed cpast dataparsers, keyed by entry-point name."""
    return dict(sorted((entry_point.name, specification)
                       for entry_point, specification in _specifications(DATAPARSER_GROUP, DataParserSpecification)))


def _specifications(group: str, kind: type) -> List[Tuple[EntryPoint, Any]]:
    """The group's entry points that load to a `kind`; one warning line names the others."""
    found, skipped = [], []
    for entry_point in entry_points(group=group):
        origin = entry_point.dist.name if entry_point.dist is not None else entry_point.value
        if _is_nerfstudio_plugin(entry_point):
            skipped.append(f"{entry_point.name} ({origin}, a nerfstudio plugin)")
            continue
        try:
            specification = entry_point.load()
        except Exception as error:  # noqa: BLE001 - a broken or foreign plugin must not stop the others
            skipped.append(f"{entry_point.name} ({origin}: {type(error).__name__} on import)")
            continue
        if not isinstance(specification, kind):
            skipped.append(f"{entry_point.name} ({origin}: a {type(specification).__module__}.{type(specification).__qualname__})")
            continue
        found.append((entry_point, specification))
    if skipped:
        print(f"warning: {group}: skipped {len(skipped)} entry point(s) that are not cpast {kind.__name__}s: "
              f"{', '.join(skipped)}", file=sys.stderr)
    return found


def _is_nerfstudio_plugin(entry_point: EntryPoint) -> bool:
    """Its distribution is nerfstudio, or requires nerfstudio and not cpast."""
    if entry_point.dist is None:
        return False
    if entry_point.dist.name.lower() == "nerfstudio":
        return True
    required = {re.split(r"[\s;<>=!~\[(]", requirement, maxsplit=1)[0].lower() for requirement in entry_point.dist.requires or ()}
    return "nerfstudio" in required and "cpast" not in required
