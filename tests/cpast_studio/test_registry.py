"""Installed beside nerfstudio and its plugins: discovery skips what it cannot use with one
warning line (without importing nerfstudio plugins), and the ns-* commands say once that they
are cpast's."""

import os
import subprocess
import sys
from pathlib import Path

from cpast_studio.utils.cli import NERFSTUDIO_NOTE

BIN = Path(sys.executable).parent


def install_throwaway_distribution(site: Path, name: str, modules: dict, entry_points: str, requires=()) -> None:
    """A distribution as pip leaves it: a .dist-info folder with METADATA and entry_points.txt."""
    info = site / f"{name.replace('-', '_')}-0.1.dist-info"
    info.mkdir(parents=True)
    requirements = "".join(f"Requires-Dist: {requirement}\n" for requirement in requires)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n{requirements}")
    (info / "entry_points.txt").write_text(entry_points)
    for module, source in modules.items():
        (site / f"{module}.py").write_text(source)


def run(command, site: Path) -> subprocess.CompletedProcess:
    return subprocess.run([str(BIN / command), "--help"], capture_output=True, text=True, timeout=120,
                          env={**os.environ, "PYTHONPATH": str(site), "COLUMNS": "200"})


def test_foreign_specs_are_skipped_with_one_warning_line(tmp_path):
    install_throwaway_distribution(
        tmp_path, "foreign-plugin",
        {"foreign_plugin": "class MethodSpecification:\n    pass\n\nforeign = MethodSpecification()\n"},
        "[nerfstudio.method_configs]\nforeign-method = foreign_plugin:foreign\nbroken-method = missing_module:spec\n",
    )
    install_throwaway_distribution(
        tmp_path, "nerfstudio-plugin", {"ns_plugin": "raise RuntimeError('a nerfstudio plugin was imported')\n"},
        "[nerfstudio.method_configs]\nns-method = ns_plugin:spec\n", requires=["nerfstudio>=1.0"],
    )
    result = run("ns-train", tmp_path)
    assert result.returncode == 0, result.stderr
    assert "cpast-fast" in result.stdout and "neus-w-fast" in result.stdout
    [warning] = result.stderr.splitlines()
    assert warning.startswith("warning: nerfstudio.method_configs: skipped 3 entry point(s) that are not cpast MethodSpecifications")
    assert "foreign-method (foreign-plugin: a foreign_plugin.MethodSpecification)" in warning
    assert "broken-method (foreign-plugin: ModuleNotFoundError on import)" in warning
    assert "ns-method (nerfstudio-plugin, a nerfstudio plugin)" in warning and "was imported" not in result.stderr


def test_the_commands_say_once_that_they_are_cpasts_when_nerfstudio_is_installed(tmp_path):
    assert run("ns-eval-mesh", tmp_path).stderr == ""
    (tmp_path / "nerfstudio").mkdir()
    (tmp_path / "nerfstudio" / "__init__.py").write_text("raise RuntimeError('nerfstudio was imported')\n")
    for command in ("ns-eval-mesh", "ns-process-data"):
        result = run(command, tmp_path)
        assert result.returncode == 0 and result.stderr.splitlines() == [NERFSTUDIO_NOTE], result.stderr


def test_a_foreign_colmap_dataparser_neither_shadows_nor_is_shadowed(tmp_path, monkeypatch, capsys):
    from cpast_studio.plugins.registry import discover_dataparsers

    install_throwaway_distribution(tmp_path, "foreign-plugin", {"foreign_parsers": "colmap = object()\n"},
                                   "[nerfstudio.dataparser_configs]\ncolmap = foreign_parsers:colmap\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    assert list(discover_dataparsers()) == ["cpast-colmap"]
    assert "skipped 1 entry point(s) that are not cpast DataParserSpecifications: colmap (foreign-plugin: a builtins.object)" in capsys.readouterr().err
