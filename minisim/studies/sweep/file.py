"""Sweep files: TOML in, one checked :class:`Sweep` out (cells, seeds and run keys).

A sweep is a base scenario, fixed overrides (``[set]``) and a grid of overrides (``[grid]``, one
axis per dotted key path, the cells being their Cartesian product), run for ``seeds`` seeds. The
format is documented key by key in ``scenarios/sweeps/README.md``.

Everything a run will do is checked here, before any run starts: the file's own keys, then every
override against the scenario loader (the fixed ones, each grid value alone, then every cell), so a
bad key anywhere is reported up front, located in the sweep file, with the loader's own message.

Seeds: seed index ``i`` gets the run seed derived from ``SeedSequence(seed).spawn(seeds)[i]``, the
same in every cell, so the cells are paired on the same households and perception noise (common
random numbers; :mod:`minisim.rng` keeps each source's stream apart). Spawned children depend
only on their index, so raising ``seeds`` keeps the earlier seeds.

A run's key is a digest of its resolved scenario and its seed: ``--resume`` recognises a run
already in ``results.jsonl`` by what it ran, not by its position in the grid.
"""

from __future__ import annotations

import itertools
import json
import math
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
import numpy as np

from minisim.model.config import Scenario
from minisim.runner.keys import key_of, scenario_digest
from minisim.scenario import Issue, ScenarioError, load_scenario
from minisim.scenario.checker import Checker, PathIndex, found
from minisim.scenario.errors import error_from_issues
from minisim.scenario.overrides import path_tokens
from minisim.scenario.toml_text import read_file, read_table

__all__ = ["Axis", "Cell", "RunSpec", "Sweep", "SweepError", "load_sweep", "run_seeds"]

_TOP_KEYS = ("name", "description", "scenario", "seeds", "seed", "learners", "mode")
_TABLES = ("set", "grid", "labels")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]*")
#: At most this many rejected combinations are listed (they usually share one cause).
_MAX_COMBINATIONS = 10
#: At most this many cells per sweep: each is checked against the loader (~1 ms) and kept with
#: its resolved scenario (~12 KB) before the first run, so a larger grid is refused at once.
MAX_CELLS = 10_000
#: At most this many seeds per cell: a run is a whole simulation (about a second for the
#: five-day lockdown house), so 100,000 seeds of one cell take half a day on 2 cores, 5,000 times
#: the shipped sweep's 20; a larger number is a typo (every seed is spawned before the first run).
MAX_SEEDS = 100_000
#: At most this many runs (cells x seeds): the plan holds every run before the first starts and
#: the tables are drawn from every row at the end (about 7 KB each in memory), so 200,000 runs
#: are 1.5 GB of rows (and more than a day on 2 cores).
MAX_RUNS = 200_000


class SweepError(ScenarioError):
    """A sweep file that cannot be used, with every problem found (as :class:`ScenarioError`)."""


@attrs.frozen
class Axis:
    """One swept setting: a dotted key path and the values it takes, with their labels."""

    path: str
    values: tuple[Any, ...]
    labels: tuple[str, ...]

    @property
    def numeric(self) -> bool:
        """Plotted against the values themselves (otherwise as evenly spaced categories)."""
        return all(isinstance(v, int | float) and not isinstance(v, bool) for v in self.values)


@attrs.frozen
class Cell:
    """One point of the grid: the value index on each axis, its overrides and its scenario."""

    index: int
    at: tuple[int, ...]
    overrides: Mapping[str, Any]
    scenario: Scenario = attrs.field(repr=False, eq=False)
    digest: str


@attrs.frozen
class RunSpec:
    """One run of the sweep: a cell and a seed; ``key`` identifies it in ``results.jsonl``."""

    key: str
    cell: Cell
    seed_index: int
    seed: int


@attrs.frozen
class Sweep:
    """A checked sweep file: its cells (each with its resolved scenario) and its run seeds."""

    name: str
    description: str
    source: str
    scenario_path: Path
    seeds: int
    seed: int
    fixed: Mapping[str, Any]
    axes: tuple[Axis, ...]
    cells: tuple[Cell, ...] = attrs.field(repr=False)
    run_seeds: tuple[int, ...] = attrs.field(repr=False)

    def runs(self) -> list[RunSpec]:
        """Every run, seed-major: a sweep stopped early has its cells evenly covered."""
        return [
            RunSpec(key_of(cell.digest, seed), cell, i, seed)
            for i, seed in enumerate(self.run_seeds)
            for cell in self.cells
        ]


def run_seeds(seed: int, n: int) -> tuple[int, ...]:
    """The run seeds of seed indices 0..n-1: one child of ``SeedSequence(seed)`` each (63 bits,
    so any run can be repeated alone with ``minisim run --seed``)."""
    children = np.random.SeedSequence(seed).spawn(n)
    return tuple(int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children)


def label(value: object) -> str:
    """A value as shown in tables and on plot axes."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int | float | str):
        return str(value)
    text = json.dumps(value, default=str, ensure_ascii=False)
    return text if len(text) <= 40 else text[:37] + "..."


def _quoted(table: str, path: str) -> str:
    return f'{table}."{path}"'


def flatten_keys(table: Mapping[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    """``{"a": {"b": 1}}`` -> ``[("a.b", 1)]``: TOML's dotted keys and sub-tables read as dotted
    paths. A table with a ``dist`` key is a distribution, a value in its own right."""
    out = []
    for name, value in table.items():
        path = f"{prefix}.{name}" if prefix else name
        if isinstance(value, dict) and value and "dist" not in value:
            out += flatten_keys(value, path)
        else:
            out.append((path, value))
    return out


def _value_key(value: object) -> object:
    """A hashable key equal for values :func:`_same` calls equal (the same setting), so repeated
    values are found in one pass: numbers by value (``0`` and ``0.0``), booleans apart from
    them, anything else by type and content (arrays and tables frozen, compared as ``==``)."""
    if isinstance(value, bool):
        return ("bool", value)
    if isinstance(value, int | float):
        return ("number", value)
    return (type(value), _frozen(value))


def _frozen(value: object) -> object:
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    if isinstance(value, dict):
        return frozenset((k, _frozen(v)) for k, v in value.items())
    return value


def named(ck: Checker, raw: Mapping[str, Any], path: Path) -> dict[str, Any]:
    """A plan file's ``name`` (a folder name, default the file's stem) and ``description``,
    checked (shared by sweep and calibration files)."""
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        ck.error(
            "name",
            "expected a name usable as a folder (letters, digits, '.', '_', '-'), found "
            + found(name),
        )
    description = raw.get("description", "")
    if not isinstance(description, str):
        ck.error("description", f"expected a string, found {found(description)}")
    return {"name": name, "description": description}


def every_value_gets(texts: list[list[str]]) -> list[str]:
    """The messages that every value of a grid key gets, in order: the key's fault (an unknown
    key), said once for the key (a sweep's and a study's grid)."""
    common = set(texts[0]).intersection(*texts[1:]) if len(texts) > 1 else set()
    return [text for text in dict.fromkeys(texts[0]) if text in common]


def _scenario_key_hints(ck: Checker, raw: dict[str, Any], first: int) -> None:
    """An unknown top-level key that is (or nearly is) a scenario's: say where it goes."""
    import difflib

    from minisim.scenario.top import SECTIONS, TOP_FIELDS

    theirs = [k for k in (*TOP_FIELDS, *SECTIONS) if k not in _TOP_KEYS]
    ours = (*_TOP_KEYS, *_TABLES)
    for i in range(first, len(ck.issues)):
        issue = ck.issues[i]
        close = difflib.get_close_matches(issue.key, theirs, n=1)
        own = difflib.get_close_matches(issue.key, ours, n=1)  # a slip of the sweep's own key
        if issue.key in raw and close and not own:
            hint = f'; a scenario\'s key ("{close[0]}"?) goes under [set] (every run) or [grid]'
            ck.issues[i] = attrs.evolve(issue, message=issue.message + hint)


def _parse(ck: Checker, raw: dict[str, Any], path: Path) -> dict[str, Any] | None:
    """The file's own keys, checked; ``None`` when something is wrong (already reported)."""
    before = len(ck.issues)
    ck.unknown(raw, "", (*_TOP_KEYS, *_TABLES))
    _scenario_key_hints(ck, raw, before)
    out: dict[str, Any] = named(ck, raw, path)
    if "scenario" not in raw:
        ck.error("scenario", "missing: the base scenario file, relative to this sweep file")
    elif not isinstance(raw["scenario"], str) or not raw["scenario"]:
        ck.error("scenario", f"expected a path (a string), found {found(raw['scenario'])}")
    else:
        out["scenario"] = path.parent / raw["scenario"]
    if "seeds" not in raw:
        ck.error("seeds", "missing: how many seeds each cell runs, e.g. seeds = 20")
        out["seeds"] = None
    else:
        out["seeds"] = ck.count(raw["seeds"], "seeds", 1, MAX_SEEDS)
    seed = raw.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        ck.error("seed", f"expected a non-negative integer, found {found(seed)}")
    out["seed"] = seed

    fixed: dict[str, Any] = {}
    owner: dict[str, str] = {}  # override path -> the sweep key that sets it
    claimed = PathIndex()  # the same paths, looked up by overlap in linear time

    def claim(path: str, key: str) -> bool:
        try:
            path_tokens(path)
        except ValueError as err:
            ck.error(key, str(err))
            return False
        other = claimed.first_overlap(path)
        if other is not None:
            ck.error(key, f"overlaps {owner[other]}: give each setting once")
            return False
        owner[path] = key
        claimed.add(path)
        return True

    if "learners" in raw:
        learners = raw["learners"]
        if (
            not isinstance(learners, list)
            or not learners
            or not all(isinstance(x, str) for x in learners)
        ):
            ck.error(
                "learners", f"expected a non-empty array of learner ids, found {found(learners)}"
            )
        elif claim("learning.learners", "learners"):
            fixed["learning.learners"] = learners
    axes: list[tuple[str, list[Any], str]] = []  # (path, values, sweep key)
    if "mode" in raw:
        mode = raw["mode"]
        modes = mode if isinstance(mode, list) else [mode]
        if not modes or any(m not in ("shared", "twins") for m in modes):
            ck.error("mode", f'expected "shared", "twins" or an array of them, found {found(mode)}')
        elif len(set(modes)) < len(modes):
            ck.error("mode", "expected each mode once")
        elif claim("learning.mode", "mode"):
            if isinstance(mode, list) and len(modes) > 1:
                axes.append(("learning.mode", modes, "mode"))
            else:
                fixed["learning.mode"] = modes[0]
    tables = {}
    for name in _TABLES:
        value = raw.get(name, {})
        if not isinstance(value, dict):
            ck.error(name, f"expected a table of dotted key paths, found {found(value)}")
            value = {}
        tables[name] = value
    for path, value in flatten_keys(tables["set"]):
        if claim(path, _quoted("set", path)):
            fixed[path] = value
    for path, values in flatten_keys(tables["grid"]):
        key = _quoted("grid", path)
        if not isinstance(values, list) or not values:
            ck.error(key, f"expected a non-empty array of values, found {found(values)}")
            continue
        bad = False
        first_of: dict[object, int] = {}
        for j, value in enumerate(values):
            first = first_of.setdefault(_value_key(value), j)
            if first < j:
                ck.error(f"{key}[{j}]", f"the same value as [{first}]: give each value once")
                bad = True
        if not bad and claim(path, key):
            axes.append((path, values, key))
    labels: dict[str, tuple[str, ...]] = {}
    known = {path: values for path, values, _ in axes}
    for path, names in flatten_keys(tables["labels"]):
        key = _quoted("labels", path)
        if path not in known:
            ck.error(key, "expected the path of a [grid] axis")
        elif (
            not isinstance(names, list)
            or not all(isinstance(n, str) and n for n in names)
            or len(names) != len(known[path])
        ):
            ck.error(
                key,
                f"expected an array of {len(known[path])} non-empty strings (one per value), "
                f"found {found(names)}",
            )
        elif len(set(names)) < len(names):
            ck.error(key, "expected each label once")
        else:
            labels[path] = tuple(names)
    cells = math.prod(len(values) for _, values, _ in axes)
    if cells > MAX_CELLS:
        shape = " x ".join(str(len(values)) for _, values, _ in axes)
        ck.error(
            "grid",
            f"{cells:,} cells ({shape}): a sweep has at most {MAX_CELLS:,} (each is checked and "
            "kept before the first run); split it or thin an axis",
        )
    elif out["seeds"] is not None and cells * out["seeds"] > MAX_RUNS:
        ck.error(
            "seeds",
            f"expected at most {MAX_RUNS:,} runs in all (cells x seeds), found {cells:,} cells x "
            f"{out['seeds']:,} seeds = {cells * out['seeds']:,} runs (every run is planned "
            "before the first and every row kept for the tables): fewer seeds or a thinner grid",
        )
    out["fixed"] = fixed
    out["owner"] = owner
    out["axes"] = [
        (Axis(p, tuple(v), labels.get(p) or tuple(label(x) for x in v)), key) for p, v, key in axes
    ]
    return None if ck.issues else out


def _same(a: object, b: object) -> bool:
    """Equal as settings: ``0`` and ``0.0`` are the same value, ``0`` and ``false`` are not."""
    if isinstance(a, bool) or isinstance(b, bool):
        return type(a) is type(b) and a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return a == b
    return type(a) is type(b) and a == b


def _load(
    scenario_path: Path, overrides: Mapping[str, Any]
) -> tuple[Scenario | None, tuple[Issue, ...]]:
    try:
        return load_scenario(scenario_path, overrides), ()
    except ScenarioError as err:
        return None, err.issues


def _without_note(issue: Issue) -> tuple[str | None, str]:
    """The override an issue of the loader blames (if any), and the issue without that note."""
    if not issue.override:
        return issue.key or None, str(issue)
    return issue.override, str(issue.without_note())


def _check_scenarios(ck: Checker, parsed: dict[str, Any]) -> list[Cell]:
    """Every override against the loader: fixed ones, each grid value alone, every cell."""
    path: Path = parsed["scenario"]
    fixed: dict[str, Any] = parsed["fixed"]
    owner_of: dict[str, str] = parsed["owner"]
    _, issues = _load(path, fixed)
    for issue in issues:
        if issue.key == "" and issue.message.startswith("cannot read"):
            ck.error("scenario", f"cannot use {path}: {issue.message}")
            continue
        blamed, text = _without_note(issue)
        key = owner_of.get(blamed or "", "scenario")
        what = "the scenario rejects this override" if key != "scenario" else "the scenario"
        ck.error(key, f"{what}: {text}")
    if ck.issues:
        return []
    axes: list[tuple[Axis, str]] = parsed["axes"]
    for axis, key in axes:
        texts = [
            [_without_note(issue)[1] for issue in _load(path, {**fixed, axis.path: value})[1]]
            for value in axis.values
        ]
        common = every_value_gets(texts)
        for text in common:
            ck.error(key, f"the scenario rejects every value: {text}")
        for j, value_texts in enumerate(texts):
            for text in value_texts:
                if text not in common:
                    ck.error(f"{key}[{j}]", f"the scenario rejects this value: {text}")
    if ck.issues:
        return []
    cells: list[Cell] = []
    rejected = 0
    seen: dict[str, Cell] = {}
    for index, at in enumerate(itertools.product(*(range(len(a.values)) for a, _ in axes))):
        overrides = {a.path: a.values[j] for (a, _), j in zip(axes, at, strict=True)}
        scenario, issues = _load(path, {**fixed, **overrides})
        if issues:
            rejected += 1
            if rejected <= _MAX_COMBINATIONS:
                combo = ", ".join(f"{p} = {label(v)}" for p, v in overrides.items())
                for issue in issues:
                    ck.error(
                        "grid", f"the scenario rejects the cell {combo}: {_without_note(issue)[1]}"
                    )
            continue
        assert scenario is not None
        cell = Cell(index, tuple(at), overrides, scenario, scenario_digest(scenario))
        if cell.digest in seen:
            other = seen[cell.digest]
            ck.error(
                "grid",
                f"cells {_combo(other)} and {_combo(cell)} give the same scenario: "
                "a sweep runs each scenario once",
            )
        seen[cell.digest] = cell
        cells.append(cell)
    if rejected > _MAX_COMBINATIONS:
        ck.error("grid", f"... and {rejected - _MAX_COMBINATIONS} more cells rejected")
    return cells


def _combo(cell: Cell) -> str:
    return "{" + ", ".join(f"{p} = {label(v)}" for p, v in cell.overrides.items()) + "}"


def parse_sweep(text: str, source: str | Path) -> Sweep:
    """The sweep in TOML ``text`` read from ``source`` (which locates its scenario and names it
    in errors), with every override checked against the scenario loader.

    Raises :class:`SweepError` listing every problem found, as ``<file>: <key>: <message>``.
    """
    source_path = Path(source)
    source = str(source)
    raw = read_table(text, source, SweepError)
    ck = Checker(source)
    parsed = _parse(ck, raw, source_path)
    if parsed is None:
        raise _error(ck)
    cells = _check_scenarios(ck, parsed)
    if ck.issues:
        raise _error(ck)
    return Sweep(
        name=parsed["name"],
        description=parsed["description"],
        source=source,
        scenario_path=parsed["scenario"],
        seeds=parsed["seeds"],
        seed=parsed["seed"],
        fixed=parsed["fixed"],
        axes=tuple(a for a, _ in parsed["axes"]),
        cells=tuple(cells),
        run_seeds=run_seeds(parsed["seed"], parsed["seeds"]),
    )


def load_sweep(path: str | Path) -> Sweep:
    """The sweep file at ``path`` (see :func:`parse_sweep`)."""
    return parse_sweep(read_file(path, SweepError, "sweep file"), path)


def _error(ck: Checker) -> SweepError:
    return error_from_issues(ck.issues, SweepError)


def swept(sweep: Sweep) -> Sequence[Axis]:
    """The axes that vary (an axis of one value is a fixed setting)."""
    return [a for a in sweep.axes if len(a.values) > 1]
