"""Fail unless every dependency the installed cpast declares (core and the given extras) is
installed at exactly its floor: the floor stage of .ci/run proves the floors only if the
constraints file pinned them all."""

import re
import sys
from importlib.metadata import requires, version

from packaging.version import Version

REQUIREMENT = re.compile(r"^([A-Za-z0-9_.-]+)>=([^,;\s]+)(?:\s*;\s*extra\s*==\s*\"(\w+)\")?$")


def main(extras) -> int:
    wrong = []
    for requirement in requires("cpast"):
        match = REQUIREMENT.match(requirement.strip())
        if match is None:
            wrong.append(f"{requirement}: not of the form name>=floor")
            continue
        name, floor, extra = match.groups()
        if extra is not None and extra not in extras:
            continue
        installed = version(name)
        print(f"{name:24} floor {floor:10} installed {installed}")
        if Version(installed) != Version(floor):
            wrong.append(f"{name}: installed {installed}, floor {floor}")
    for line in wrong:
        print(f"error: {line}", file=sys.stderr)
    return 1 if wrong else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
