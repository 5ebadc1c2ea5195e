"""The package's layering (README, "How it is built"), read from the source: no import
cycles, and the lower floors never import the upper ones."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "minisim"


def _module_name(path: Path) -> str:
    parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path, *, top_level_only: bool) -> set[str]:
    """The minisim modules ``path`` imports (``from minisim import x`` names x's module)."""
    tree = ast.parse(path.read_text())
    nodes = tree.body if top_level_only else ast.walk(tree)
    here = _module_name(path)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    out: set[str] = set()
    for node in nodes:
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names if a.name.startswith("minisim")}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            if not module.startswith("minisim"):
                continue
            out.add(module)
            for alias in node.names:
                candidate = f"{module}.{alias.name}"
                if _exists(candidate):
                    out.add(candidate)
    return out - {here}


def _exists(module: str) -> bool:
    path = PACKAGE.parent / module.replace(".", "/")
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def _graph(top_level_only: bool) -> dict[str, set[str]]:
    return {
        _module_name(p): _imports(p, top_level_only=top_level_only) for p in PACKAGE.rglob("*.py")
    }


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(graph.get(node, ())):
            if dep.startswith(f"{node}."):
                continue  # a package importing its own submodule in __init__
            if state.get(dep) == 1:
                return stack[stack.index(dep) :] + [dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


@pytest.mark.parametrize("top_level_only", [True, False], ids=["module-level", "with-lazy"])
def test_no_import_cycles(top_level_only):
    graph = _graph(top_level_only)
    # a package's __init__ re-exporting its submodules is not a cycle of concerns
    for name in list(graph):
        graph[name] = {d for d in graph[name] if not name.startswith(f"{d}.")}
    assert _cycle(graph) is None, " -> ".join(_cycle(graph) or [])


def _imports_anything(module_path: Path, forbidden: tuple[str, ...]) -> set[str]:
    tree = ast.parse(module_path.read_text())
    names: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
            names.add(node.module)
    return {n for n in names if n.split(".")[0] in forbidden or n.startswith(forbidden)}


@pytest.mark.parametrize(
    "files, forbidden",
    [
        # floor 0: pure equations, learners and metrics know nothing of SimPy or scenarios
        (
            ["drives.py", "metrics.py", "learners"],
            ("simpy", "minisim.scenario", "minisim.simulation", "minisim.runner", "rich"),
        ),
        # the simulation and everything below it: no traces, faces, terminals or plots
        (
            ["simulation.py", "robot.py", "agent.py", "household", "clock.py", "events.py"],
            ("minisim.trace", "minisim.cli", "minisim.runner", "rich", "matplotlib"),
        ),
        # the trace reads event records and the config, never the simulation
        (["trace"], ("minisim.simulation", "minisim.robot", "minisim.runner", "minisim.cli")),
        # the runner is below the faces
        (["runner"], ("minisim.cli", "minisim.reproduce", "minisim.sweep", "rich")),
    ],
)
def test_lower_floors_do_not_import_upper_ones(files, forbidden):
    for name in files:
        target = PACKAGE / name
        paths = target.rglob("*.py") if target.is_dir() else [target]
        for path in paths:
            found = _imports_anything(path, forbidden)
            assert not found, f"{path.relative_to(PACKAGE)} imports {sorted(found)}"
