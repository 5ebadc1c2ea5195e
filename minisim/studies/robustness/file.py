"""Study files: TOML in, one checked :class:`Study` out (its worlds, cells and seeds).

A study is one or more worlds (a scenario file with optional overrides), a grid of settings
(every combination is a cell of every world), the learners, seeds, checkpoint times and a
reference learner. The format is documented key by key in ``docs/studies.md``.

Everything a run will do is checked here, before any run starts, with the scenario checker's
contract (``file: key: message``, every problem at once): the file's own keys, then each world's
overrides, each grid value alone and every cell against the scenario loader, so a bad key is
reported up front, located in the study file.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import attrs

from minisim.model.config import DAY, HOUR, Scenario, weekly_routine
from minisim.model.spaces import LEARNER_IDS
from minisim.runner.keys import scenario_digest, world_digest
from minisim.scenario import Issue, ScenarioError, load_scenario
from minisim.scenario.checker import Checker, found, suggest
from minisim.scenario.errors import error_from_issues
from minisim.scenario.overrides import path_tokens
from minisim.scenario.toml_text import read_file, read_table
from minisim.studies.sweep.file import Axis, every_value_gets, flatten_keys, label
from minisim.units import format_duration, parse_duration

_TOP_KEYS = (
    "name",
    "description",
    "learners",
    "reference",
    "seeds",
    "households",
    "search_households",
    "duration",
    "checkpoints",
    "epsilon",
    "seed",
    "world",
    "grid",
)
_WORLD_KEYS = ("name", "scenario", "set")
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9._-]*")
#: Upper bounds that keep a study something a machine can hold (each is far above any use).
MAX_SEEDS = 1000
MAX_HOUSEHOLDS = 1000
MAX_CELLS = 1000
MAX_CHECKPOINTS = 2000


class StudyError(ScenarioError):
    """A study file that cannot be used, with every problem found (as :class:`ScenarioError`)."""


@attrs.frozen
class Cell:
    """One world at one point of the grid: its settings, its resolved scenario (the learners in
    twins mode) and the digests that key its caches."""

    world: str
    index: int
    settings: Mapping[str, Any]
    scenario: Scenario = attrs.field(repr=False, eq=False)
    #: the scenario a learning run runs (learners included)
    run_digest: str
    #: what a fixed policy's value depends on (household, model, sensors: no learners)
    world_digest: str

    @property
    def label(self) -> str:
        """The cell's settings as a reader sees them (``miss_rate=0.1, false_rate=0``)."""
        return ", ".join(f"{k.rpartition('.')[2]}={label(v)}" for k, v in self.settings.items())


@attrs.frozen
class World:
    """A scenario file and the overrides a study lays on it."""

    name: str
    scenario_path: Path
    overrides: Mapping[str, Any]


@attrs.frozen
class Study:
    """A checked study file."""

    name: str
    description: str
    source: str
    text: str = attrs.field(repr=False)
    learners: tuple[str, ...]
    reference: str
    seeds: int
    households: int
    search_households: int
    duration_ms: int | None
    checkpoint_ms: int
    epsilon: float
    seed: int
    worlds: tuple[World, ...]
    axes: tuple[Axis, ...]
    cells: tuple[Cell, ...] = attrs.field(repr=False)
    #: What the worlds' scenarios warn of, and a weekly household that starts on one day for
    #: every seed: runnable, but probably not what was meant (the command prints them).
    warnings: tuple[str, ...] = attrs.field(default=(), repr=False, eq=False)

    def checkpoints_h(self, cell: Cell) -> list[float]:
        """The checkpoint times of a cell's runs, in hours: 0 (before learning), then every
        ``checkpoints`` to the end."""
        end = cell.scenario.duration_ms
        return [t / HOUR for t in range(0, end + 1, self.checkpoint_ms)]


def _count(ck: Checker, raw: Mapping[str, Any], key: str, default: int, low: int, high: int):
    return ck.count(raw.get(key, default), key, low, high)


def _parse(ck: Checker, raw: dict[str, Any], path: Path) -> dict[str, Any]:
    """The file's own keys, checked (problems reported on ``ck``)."""
    ck.unknown(raw, "", _TOP_KEYS)
    out: dict[str, Any] = {}
    name = raw.get("name", path.stem)
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        ck.error("name", f"expected a name usable as a folder name, found {found(name)}")
    out["name"] = name
    description = raw.get("description", "")
    if not isinstance(description, str):
        ck.error("description", f"expected a string, found {found(description)}")
    out["description"] = description if isinstance(description, str) else ""

    learners = raw.get("learners", list(LEARNER_IDS))
    if (
        not isinstance(learners, list)
        or not learners
        or not all(isinstance(x, str) and x for x in learners)
    ):
        ck.error("learners", f"expected a non-empty array of learner ids, found {found(learners)}")
        learners = []
    elif len(set(learners)) < len(learners):
        ck.error("learners", "expected each learner once")
    out["learners"] = tuple(learners)
    reference = raw.get("reference", learners[0] if learners else "")
    if learners and reference not in learners:
        ck.error(
            "reference",
            f"expected one of the study's learners ({', '.join(learners)}), found "
            f"{found(reference)}{suggest(reference, learners)}",
        )
    out["reference"] = reference

    out["seeds"] = _count(ck, raw, "seeds", 10, 1, MAX_SEEDS)
    out["households"] = _count(ck, raw, "households", 8, 2, MAX_HOUSEHOLDS)
    default_search = out["households"] or 8
    out["search_households"] = _count(
        ck, raw, "search_households", default_search, 2, MAX_HOUSEHOLDS
    )
    out["seed"] = _count(ck, raw, "seed", 0, 0, 2**63 - 1)

    out["duration_ms"] = None
    if "duration" in raw:
        out["duration_ms"] = _duration(ck, raw["duration"], "duration")
    out["checkpoint_ms"] = _duration(ck, raw.get("checkpoints", "2h"), "checkpoints")
    if out["checkpoint_ms"] is not None and out["checkpoint_ms"] % HOUR:
        ck.error(
            "checkpoints",
            f"expected whole hours (the lived wellbeing is binned by the hour), found "
            f"{format_duration(out['checkpoint_ms'])}",
        )
        out["checkpoint_ms"] = None

    epsilon = raw.get("epsilon", 0.02)
    if (
        isinstance(epsilon, bool)
        or not isinstance(epsilon, int | float)
        or not 0 < epsilon < 1
        or not math.isfinite(epsilon)
    ):
        hint = " (a fraction: 2 % is 0.02)" if isinstance(epsilon, int | float) else ""
        ck.error("epsilon", f"expected a number in (0, 1){hint}, found {found(epsilon)}")
    out["epsilon"] = epsilon

    out["worlds"] = _worlds(ck, raw.get("world"), path)
    out["grid"] = _grid(ck, raw.get("grid"))
    return out


def _duration(ck: Checker, value: object, key: str) -> int | None:
    try:
        ms = parse_duration(value)
    except ValueError as err:
        ck.error(key, str(err))
        return None
    if ms <= 0:
        ck.error(key, f"expected a positive duration, found {found(value)}")
        return None
    return ms


def _worlds(ck: Checker, raw: object, path: Path) -> list[World]:
    if raw is None:
        ck.error("world", 'missing: at least one [[world]] with scenario = "FILE.toml"')
        return []
    if not isinstance(raw, list) or not raw or not all(isinstance(w, dict) for w in raw):
        ck.error("world", f"expected one or more [[world]] tables, found {found(raw)}")
        return []
    out, names = [], set()
    for i, table in enumerate(raw):
        key = f"world[{i}]"
        ck.unknown(table, key, _WORLD_KEYS)
        name = table.get("name", f"world{i}")
        if not isinstance(name, str) or not _NAME.fullmatch(name):
            ck.error(f"{key}.name", f"expected a name usable as a folder, found {found(name)}")
            continue
        if name in names:
            ck.error(f"{key}.name", f'"{name}" names another world too: give each its own')
        names.add(name)
        scenario = table.get("scenario")
        if not isinstance(scenario, str) or not scenario:
            ck.error(
                f"{key}.scenario",
                f"expected a scenario file (relative to this study file), found {found(scenario)}",
            )
            continue
        overrides = table.get("set", {})
        if not isinstance(overrides, dict):
            ck.error(
                f"{key}.set", f"expected a table of dotted key paths, found {found(overrides)}"
            )
            continue
        out.append(World(name, path.parent / scenario, dict(flatten_keys(overrides))))
    return out


def _grid(ck: Checker, raw: object) -> list[Axis]:
    if raw is None or raw == {}:
        ck.error(
            "grid",
            "missing or empty: the perception settings to study, e.g. [grid] "
            '"perception.user.miss_rate" = [0, 0.1, 0.3]',
        )
        return []
    if not isinstance(raw, dict):
        ck.error("grid", f"expected a table of dotted key paths, found {found(raw)}")
        return []
    axes = []
    for path, values in flatten_keys(raw):
        key = f'grid."{path}"'
        try:
            path_tokens(path)
        except ValueError as err:
            ck.error(key, str(err))
            continue
        if not isinstance(values, list) or not values:
            ck.error(key, f"expected a non-empty array of values, found {found(values)}")
            continue
        labels = [label(v) for v in values]
        if len(set(labels)) < len(labels):
            ck.error(key, "expected each value once")
            continue
        axes.append(Axis(path, tuple(values), tuple(labels)))
    return axes


def _load(path: Path, overrides: Mapping[str, Any]) -> tuple[Scenario | None, tuple[Issue, ...]]:
    try:
        return load_scenario(path, overrides), ()
    except ScenarioError as err:
        return None, err.issues


def _blame(ck: Checker, issues: tuple[Issue, ...], owner: Mapping[str, str], default: str) -> None:
    """Report the loader's issues on the study key whose override caused each."""
    for issue in issues:
        key = owner.get(issue.override, default) if issue.override else default
        ck.error(key, f"the scenario rejects this: {_text(issue)}")


def _grid_key(ck: Checker, path: Path, fixed: dict[str, Any], axis: Axis, where: str) -> None:
    """Each value of a grid key alone against the scenario; what every value gets is the
    key's fault (an unknown key, say): said once, for the key, as a sweep does."""
    key = f'grid."{axis.path}"'
    per_value = [_load(path, {**fixed, axis.path: value})[1] for value in axis.values]
    common = every_value_gets([[_text(x) for x in issues] for issues in per_value])
    for text in common:
        ck.error(key, f"the scenario rejects every value: {text}")
    for j, issues in enumerate(per_value):
        own = tuple(x for x in issues if _text(x) not in common)
        _blame(ck, own, {axis.path: f"{key}[{j}]"}, where)


def _text(issue: Issue) -> str:
    return str(issue.without_note()) if issue.override else str(issue)


def _cells(ck: Checker, parsed: dict[str, Any]) -> list[Cell]:
    """Every world's overrides, then each grid value alone, then every cell, against the
    scenario loader; the cells in world-major, grid order."""
    axes: list[Axis] = parsed["grid"]
    cells: list[Cell] = []
    for i, world in enumerate(parsed["worlds"]):
        fixed: dict[str, Any] = {
            **world.overrides,
            "learning.learners": list(parsed["learners"]),
            "learning.mode": "twins",
        }
        owner = {p: f'world[{i}].set."{p}"' for p in world.overrides}
        owner["learning.learners"] = "learners"
        owner["learning.mode"] = f"world[{i}].set"
        if parsed["duration_ms"] is not None:
            fixed["duration"] = format_duration(parsed["duration_ms"])
            owner["duration"] = "duration"
        clash = [a.path for a in axes if a.path in fixed]
        for path in clash:
            ck.error(f'grid."{path}"', f"is also set by {owner[path]}: give each setting once")
        if clash:
            continue
        scenario, issues = _load(world.scenario_path, fixed)
        if issues:
            unread = [x for x in issues if x.message.startswith("cannot read")]
            for x in unread:  # one line: the file, and why
                ck.error(f"world[{i}].scenario", f"cannot use {world.scenario_path}: {x.message}")
            rest = tuple(x for x in issues if x not in unread)
            _blame(ck, rest, owner, f"world[{i}].scenario")
            continue
        for axis in axes:
            _grid_key(ck, world.scenario_path, fixed, axis, f"world[{i}]")
        if ck.issues:
            continue
        for index, values in enumerate(itertools.product(*(a.values for a in axes))):
            settings = {a.path: v for a, v in zip(axes, values, strict=True)}
            scenario, issues = _load(world.scenario_path, {**fixed, **settings})
            if issues:
                _blame(ck, issues, {}, f"grid (world {world.name}, {settings})")
                continue
            assert scenario is not None
            cells.append(
                Cell(
                    world.name,
                    index,
                    settings,
                    scenario,
                    scenario_digest(scenario),
                    world_digest(scenario),
                )
            )
    return cells


def parse_study(text: str, source: str | Path) -> Study:
    """The study in TOML ``text`` read from ``source`` (which locates its scenarios and names it
    in errors). Raises :class:`StudyError` listing every problem found."""
    source_path = Path(source)
    raw = read_table(text, source, StudyError)
    ck = Checker(str(source))
    scenario_keys = {"person", "perception", "model", "learning", "metrics", "trace", "extends"}
    if "world" not in raw and scenario_keys & raw.keys():
        raise StudyError(
            str(source),
            "",
            "is a scenario file, not a study: run it with minisim run, or name it in a "
            'study\'s [[world]] as scenario = "..." (docs/studies.md)',
        )
    parsed = _parse(ck, raw, source_path)
    n_cells = len(parsed["worlds"]) * math.prod(len(a.values) for a in parsed["grid"])
    if n_cells > MAX_CELLS:
        ck.error("grid", f"{n_cells:,} cells: a study has at most {MAX_CELLS:,}; thin an axis")
    if ck.issues:
        raise error_from_issues(ck.issues, StudyError)
    cells = _cells(ck, parsed)
    if not ck.issues:
        _check_checkpoints(ck, parsed, cells)
    if ck.issues:
        raise error_from_issues(ck.issues, StudyError)
    return Study(
        warnings=_warnings(cells),
        name=parsed["name"],
        description=parsed["description"],
        source=str(source),
        text=text,
        learners=parsed["learners"],
        reference=parsed["reference"],
        seeds=parsed["seeds"],
        households=parsed["households"],
        search_households=parsed["search_households"],
        duration_ms=parsed["duration_ms"],
        checkpoint_ms=parsed["checkpoint_ms"],
        epsilon=float(parsed["epsilon"]),
        seed=parsed["seed"],
        worlds=tuple(parsed["worlds"]),
        axes=tuple(parsed["grid"]),
        cells=tuple(cells),
    )


def _warnings(cells: list[Cell]) -> tuple[str, ...]:
    """Each world's scenario warnings once, and D-31's: a weekly routine met on one weekday."""
    out: dict[str, None] = {}
    for cell in cells:
        scenario = cell.scenario
        for warning in scenario.warnings:
            out[f"world {cell.world}: {warning}"] = None
        span = min(scenario.duration_ms, scenario.metrics.judge_ms)
        if scenario.start_day == "fixed" and span < 7 * DAY and weekly_routine(scenario):
            day = scenario.start.strftime("%A")
            out[
                f"world {cell.world}: its household's days differ (a weekly routine or a "
                f"calendar), but every household starts on {day} {scenario.start:%Y-%m-%d} and "
                f"each value lives {format_duration(span)} from there, so the study meets its "
                f'week on {day}s only; set start_day = "by_seed" in the world\'s set to spread '
                "the households over the week (D-30, D-31)"
            ] = None
    return tuple(out)


def _check_checkpoints(ck: Checker, parsed: dict[str, Any], cells: list[Cell]) -> None:
    every = parsed["checkpoint_ms"]
    for cell in cells:
        end = cell.scenario.duration_ms
        metrics = cell.scenario.metrics
        if min(end, metrics.judge_ms) <= metrics.warmup_ms:
            ck.error(
                "duration",
                f"world {cell.world}'s runs last {format_duration(end)}: a policy's value is "
                f"measured after the {format_duration(metrics.warmup_ms)} warm-up ([metrics] "
                "warmup), so the runs must last longer",
            )
            return
        if every > end:
            ck.error(
                "checkpoints",
                f"{format_duration(every)} is past the end of world {cell.world}'s runs "
                f"({format_duration(end)}): checkpoints fall within a run",
            )
            return
        if end // every > MAX_CHECKPOINTS:
            ck.error(
                "checkpoints",
                f"{end // every:,} checkpoints per run: at most {MAX_CHECKPOINTS:,}; "
                "take them further apart",
            )
            return


def load_study(path: str | Path) -> Study:
    """The study file at ``path`` (see :func:`parse_study`)."""
    return parse_study(read_file(path, StudyError, "study file"), path)
