"""The package's layering (docs/architecture.md), read from the source: no import circle (a
package's ``__init__`` importing its submodules counts), every import points down the floors
of docs/architecture.md, no private name crosses a package, and no module of the package or of
its tests (tests/*.py) is over 500 lines."""

from __future__ import annotations

import ast
import functools
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
PACKAGE = REPO / "minisim"
TESTS = REPO / "tests"
ARCHITECTURE = REPO / "docs" / "architecture.md"
MAX_LINES = 500


def _module_name(path: Path, root: Path) -> str:
    parts = path.relative_to(root.parent).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _exists(module: str, root: Path) -> bool:
    path = root.parent / module.replace(".", "/")
    return path.with_suffix(".py").exists() or (path / "__init__.py").exists()


def imports(path: Path, root: Path) -> list[tuple[str, str]]:
    """``(module, name)`` for every import of the package's modules anywhere in ``path``
    (lazy ones included); ``from a import b`` where ``a.b`` is a module gives ``(a.b, "")``."""
    tree = ast.parse(path.read_text())
    here = _module_name(path, root)
    package = here if path.name == "__init__.py" else here.rpartition(".")[0]
    top = root.name
    out: list[tuple[str, str]] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, "") for a in node.names if a.name.split(".")[0] == top]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[: len(base) - node.level + 1]
                module = ".".join([*base, node.module] if node.module else base)
            else:
                module = node.module or ""
            if module.split(".")[0] != top:
                continue
            for alias in node.names:
                candidate = f"{module}.{alias.name}"
                out.append((candidate, "") if _exists(candidate, root) else (module, alias.name))
    return out


@functools.cache
def _package_imports() -> dict[Path, tuple[tuple[str, str], ...]]:
    """The package's own imports per file, read once for every test here."""
    return {path: tuple(imports(path, PACKAGE)) for path in PACKAGE.rglob("*.py")}


@functools.cache
def _package_graph() -> dict[str, frozenset[str]]:
    out = {}
    for path, found in _package_imports().items():
        here = _module_name(path, PACKAGE)
        out[here] = frozenset(m for m, _ in found) - {here}
    return out


def graph(root: Path) -> dict[str, set[str]]:
    """Module -> the modules it imports. Importing ``a.b.c`` runs ``a/__init__`` and
    ``a/b/__init__`` first, but those edges are the import system's, not the importer's: a
    circle through them is found through the ``__init__`` modules' own edges."""
    out = {}
    for path in root.rglob("*.py"):
        here = _module_name(path, root)
        out[here] = {m for m, _ in imports(path, root)} - {here}
    return out


def find_cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """One import circle, as the path that closes it, or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for dep in sorted(edges.get(node, ())):
            if state.get(dep) == 1:
                return stack[stack.index(dep) :] + [dep]
            if dep not in state and (found := visit(dep)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(edges):
        if node not in state and (found := visit(node)):
            return found
    return None


def floors() -> list[list[str]]:
    """The floors of docs/architecture.md's table, top first: the units each floor holds."""
    rows = re.findall(r"^\| *\*\*(\w+)\*\* *\|([^|]*)\|", ARCHITECTURE.read_text(), re.M)
    assert rows, f"{ARCHITECTURE} has no floor table"
    return [re.findall(r"`([\w./]+)`", units) for _, units in rows]


def unit_of(module: str, units: dict[str, int]) -> str | None:
    """The longest unit (``minisim.sim``, ``minisim.units``) a module belongs to."""
    parts = module.split(".")
    for n in range(len(parts), 0, -1):
        name = ".".join(parts[:n])
        if name in units:
            return name
    return None


def _units() -> dict[str, int]:
    levels = floors()
    out = {"minisim": len(levels) - 1}  # the root package (its version): the base floor
    for level, names in enumerate(levels):
        for name in names:
            out["minisim." + name.removesuffix(".py").replace("/", ".").strip(".")] = level
    return out


def direction_violations(edges: dict[str, set[str]]) -> list[str]:
    """Imports that go up a floor, or sideways into another unit of the same floor."""
    units = _units()
    bad = []
    for module, deps in sorted(edges.items()):
        own = unit_of(module, units)
        assert own is not None, f"{module} is on no floor of {ARCHITECTURE.name}"
        for dep in sorted(deps):
            theirs = unit_of(dep, units)
            assert theirs is not None, f"{dep} is on no floor of {ARCHITECTURE.name}"
            if theirs == own:
                continue
            if units[theirs] < units[own] or (  # a lower index is a higher floor
                units[theirs] == units[own] and (own, theirs) not in SIDEWAYS
            ):
                bad.append(f"{module} imports {dep}")
    return bad


#: Imports between units of one floor that docs/architecture.md allows, and why.
SIDEWAYS = {
    # the learner ids a scenario may not use are the trace's reserved keys
    ("minisim.scenario", "minisim.trace"),
    # a scenario's calendars are checked by expanding them over its run
    ("minisim.scenario", "minisim.household"),
    # `python -m minisim` is the console script, which is the command line
    ("minisim.__main__", "minisim.console"),
    ("minisim.console", "minisim.cli"),
}


def test_no_import_cycles():
    cycle = find_cycle(_package_graph())
    assert cycle is None, " -> ".join(cycle)


def test_a_planted_circle_through_a_package_init_is_found(tmp_path):
    # runner/__init__ imports runner.run, which imports evaluate, which imports the runner
    # package: the circle the old search missed because it skipped package -> submodule edges.
    root = tmp_path / "minisim"
    (root / "runner").mkdir(parents=True)
    (root / "__init__.py").write_text("")
    (root / "runner" / "__init__.py").write_text("from minisim.runner.run import execute\n")
    (root / "runner" / "run.py").write_text(
        "def execute():\n    from minisim.evaluate import judge\n"
    )
    (root / "evaluate.py").write_text("def judge():\n    from minisim import runner\n")
    cycle = find_cycle(graph(root))
    assert cycle is not None and set(cycle) == {
        "minisim.runner",
        "minisim.runner.run",
        "minisim.evaluate",
    }
    (root / "evaluate.py").write_text("def judge():\n    return 0\n")
    assert find_cycle(graph(root)) is None


def test_every_import_points_down_the_floors_of_the_architecture():
    bad = direction_violations(_package_graph())
    assert not bad, "\n".join(bad)


def test_an_import_up_a_floor_is_caught():
    edges = dict(_package_graph())
    edges["minisim.model.drives"] = {"minisim.sim.robot"}
    edges["minisim.trace.writer"] = {"minisim.household.people"}  # sideways, not allowed
    assert direction_violations(edges) == [
        "minisim.model.drives imports minisim.sim.robot",
        "minisim.trace.writer imports minisim.household.people",
    ]


def test_every_unit_of_the_architecture_exists():
    for unit in _units():
        assert _exists(unit, PACKAGE), f"{ARCHITECTURE.name} names {unit}, which does not exist"


def test_no_private_name_is_imported_from_another_package():
    bad = []
    for path, found in _package_imports().items():
        here = _module_name(path, PACKAGE)
        package = here if path.name == "__init__.py" else here.rpartition(".")[0]
        for module, name in found:
            source = module if (PACKAGE.parent / module.replace(".", "/")).is_dir() else None
            source = source or module.rpartition(".")[0]
            private = name.startswith("_") or module.rpartition(".")[2].startswith("_")
            if private and not name.startswith("__") and source != package:
                bad.append(f"{here} imports {module} {name}".strip())
    assert not bad, "\n".join(bad)


def test_no_module_is_over_500_lines():
    # The package's modules and the test modules (tests/*.py; tests/node is the Node.js reader's).
    # A test module past the limit is split by what its tests cover, the helpers its parts share
    # moved to a helper module of tests/ (such as tests/trace_helpers.py).
    modules = [*PACKAGE.rglob("*.py"), *TESTS.glob("*.py")]
    long = {
        str(p.relative_to(REPO)): n
        for p in modules
        if (n := len(p.read_text().splitlines())) > MAX_LINES
    }
    listed = ", ".join(f"{path} ({n} lines)" for path, n in sorted(long.items()))
    assert long == {}, f"over {MAX_LINES} lines: {listed}"


@pytest.mark.parametrize(
    "files, forbidden",
    [
        # the model's equations, learners and metrics know nothing of SimPy, scenarios or terminals
        (
            ["model", "learners", "measure/metrics.py", "measure/compare.py"],
            ("simpy", "rich", "matplotlib"),
        ),
        # the simulation and everything below it: no traces, terminals or plots
        (["sim", "household", "events.py", "rng.py"], ("rich", "matplotlib", "mcap")),
        # SimPy's internals have one home
        (["household", "measure", "model", "learners", "trace", "runner"], ("simpy.core",)),
    ],
)
def test_lower_floors_do_not_import_outside_libraries_above_them(files, forbidden):
    for name in files:
        target = PACKAGE / name
        paths = target.rglob("*.py") if target.is_dir() else [target]
        for path in paths:
            tree = ast.parse(path.read_text())
            names: set[str] = set()
            for node in ast.walk(tree):
                if isinstance(node, ast.Import):
                    names |= {a.name for a in node.names}
                elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                    names.add(node.module)
            found = {n for n in names if n.split(".")[0] in forbidden or n.startswith(forbidden)}
            assert not found, f"{path.relative_to(PACKAGE)} imports {sorted(found)}"
