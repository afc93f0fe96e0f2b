"""The layers of STYLE.md, over every import of the project's modules (inside functions too;
`if TYPE_CHECKING:` imports, which never run, left out): no import cycle; the engine
(cpast_studio) imports nothing of the method or the dataparser; the command-line scripts are
leaves that no other module imports."""

import ast
from pathlib import Path
from typing import Dict, Set

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ("cpast_studio", "cpast_method", "cpast_dataparser")
SCRIPTS = ("cpast_studio.scripts", "cpast_dataparser.process_data.command")
"""The command-line scripts (ns-*): leaves, imported by nothing (a script may use its own package's siblings)."""
TESTING = ("cpast_studio.testing",)
"""Testing aids: imported by tests and benchmarks only."""


def project_modules() -> Dict[str, Path]:
    modules = {"method_configs": REPO / "method_configs.py"}
    for package in PACKAGES:
        for path in (REPO / package).rglob("*.py"):
            parts = path.relative_to(REPO).with_suffix("").parts
            modules[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return modules


def _is_type_checking_block(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imported_names(path: Path, module: str) -> Set[str]:
    """Every module name an import statement in the file names (`from a import b` gives a.b and a)."""
    names: Set[str] = set()
    package = module if path.name == "__init__.py" else module.rpartition(".")[0]

    def visit(node: ast.AST) -> None:
        if _is_type_checking_block(node):
            for child in node.orelse:
                visit(child)
            return
        if isinstance(node, ast.Import):
            names.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            names.add(base)
            names.update(f"{base}.{alias.name}" for alias in node.names)
        for child in ast.iter_child_nodes(node):
            visit(child)

    visit(ast.parse(path.read_text(encoding="utf-8")))
    return names


def import_graph() -> Dict[str, Set[str]]:
    """module -> the project modules it imports (and the packages whose __init__ that runs)."""
    modules = project_modules()
    graph = {}
    for module, path in modules.items():
        targets = set()
        for name in imported_names(path, module):
            parts = name.split(".")
            targets.update(".".join(parts[:i]) for i in range(1, len(parts) + 1) if ".".join(parts[:i]) in modules)
        graph[module] = targets - {module}
    return graph


def cycles(graph: Dict[str, Set[str]]) -> list:
    """The strongly connected components of more than one module (Tarjan's algorithm)."""
    index, low, stack, on_stack, found, counter = {}, {}, [], set(), [], [0]

    def connect(node: str) -> None:
        index[node] = low[node] = counter[0]
        counter[0] += 1
        stack.append(node)
        on_stack.add(node)
        for target in sorted(graph[node]):
            if target not in index:
                connect(target)
                low[node] = min(low[node], low[target])
            elif target in on_stack:
                low[node] = min(low[node], index[target])
        if low[node] == index[node]:
            component = []
            while True:
                member = stack.pop()
                on_stack.discard(member)
                component.append(member)
                if member == node:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for node in sorted(graph):
        if node not in index:
            connect(node)
    return found


def _in(module: str, prefixes) -> bool:
    return any(module == prefix or module.startswith(prefix + ".") for prefix in prefixes)


def test_the_graph_sees_imports_inside_functions():
    graph = import_graph()
    # eval_utils imports the checkpoints module inside eval_setup only
    assert "cpast_studio.engine.checkpoints" in graph["cpast_studio.utils.eval_utils"]


def test_no_import_cycle_among_the_projects_modules():
    assert cycles(import_graph()) == []


def test_the_engine_imports_no_method_and_no_dataparser():
    def wrong(module: str, target: str) -> bool:
        return _in(module, ("cpast_studio",)) and _in(target, ("cpast_method", "cpast_dataparser", "method_configs"))

    assert wrong_imports(wrong) == {}


def wrong_imports(rule) -> dict:
    """{module: the targets it may not import} for `rule(module, target)` True where wrong."""
    found = {module: sorted(target for target in targets if rule(module, target)) for module, targets in import_graph().items()}
    return {module: targets for module, targets in found.items() if targets}


def test_nothing_imports_a_command_line_script():
    def wrong(module: str, target: str) -> bool:
        if target == "cpast_dataparser.process_data.command":
            return True
        return _in(target, ("cpast_studio.scripts",)) and target != "cpast_studio.scripts" and not _in(module, ("cpast_studio.scripts",))

    assert wrong_imports(wrong) == {}


def test_nothing_at_run_time_imports_the_testing_aids():
    assert wrong_imports(lambda module, target: _in(target, TESTING) and not _in(module, TESTING)) == {}
