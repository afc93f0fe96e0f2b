"""The README is the user's manual: short, and it names every command and every method."""

import re
from pathlib import Path

from cpast_studio.plugins.registry import discover_methods

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
MAX_LINES = 250  # issue 19: a manual, not a lab notebook; the record lives in docs/


def test_the_readme_is_at_most_250_lines():
    assert len(README.splitlines()) <= MAX_LINES


def test_the_readme_names_every_command_and_every_method():
    pyproject = (REPO / "pyproject.toml").read_text()
    scripts = re.findall(r"^(ns-[a-z-]+) = ", pyproject.split("[project.scripts]")[1].split("\n[")[0], re.M)
    assert len(scripts) >= 7
    named = set(re.findall(r"`([a-z][a-z0-9-]*)[ `]", README))
    missing = (set(scripts) | set(discover_methods())) - named
    assert not missing, f"not in the README: {sorted(missing)}"


def test_the_docs_the_readme_points_to_exist():
    for page in re.findall(r"docs/[a-z_]+\.md", README):
        assert (REPO / page).is_file(), page
