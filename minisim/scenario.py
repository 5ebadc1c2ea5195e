"""Scenario files: TOML in, one frozen :class:`minisim.config.Scenario` out.

A scenario states only what differs from MODEL.md; every omitted key keeps the default of the
matching record in :mod:`minisim.config` (the single home of Tables 1-2 and the D-n defaults), so
partial tables such as ``[model.drives.boredom] drift = 0.5`` merge onto the defaults via
``attrs.evolve``. The format is documented key by key in ``scenarios/README.md``.

The file is checked by a small hand-written walker rather than cattrs: the format has its own
spellings (``"1h30m"``, ``"22:30-06:45"``, ``"1/n"``, drives by name rather than by position) and
merges onto defaults, and the walker collects *every* problem with its key path
(``person[1].visits[0]``) so a user fixes a file in one pass instead of one error at a time.
"""

from __future__ import annotations

import copy
import datetime as dt
import difflib
import json
import math
import re
import tomllib
import typing
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from pathlib import Path

import attrs

from minisim import units
from minisim.config import (
    Drive,
    Exploration,
    Exponential,
    Fixed,
    Learner,
    Learning,
    LogNormal,
    Metrics,
    Model,
    Perception,
    Person,
    Poisson,
    RateWindow,
    Scenario,
    Scripted,
    Stimulus,
    Trace,
    Uniform,
    Visit,
)
from minisim.distributions import Distribution
from minisim.spaces import BEHAVIOURS, DRIVES, STIMULI

__all__ = ["Issue", "ScenarioError", "load_scenario", "parse_scenario"]


# --------------------------------------------------------------------------------------------
# Errors


@attrs.frozen
class Issue:
    """One problem in a scenario: where (file and key path, or line and column) and what."""

    source: str
    key: str
    message: str
    line: int | None = None
    column: int | None = None

    def __str__(self) -> str:
        where = self.source if self.line is None else f"{self.source}:{self.line}:{self.column}"
        return f"{where}: {self.key}: {self.message}" if self.key else f"{where}: {self.message}"


class ScenarioError(Exception):
    """A scenario that cannot be used, with every problem found (``issues``, in file order).

    ``source``, ``key`` and ``message`` are those of the first issue, for callers that show one;
    ``str()`` lists all of them, one per line, as ``<file>: <key>: <message>``.
    """

    def __init__(
        self,
        source: str,
        key: str,
        message: str,
        *,
        line: int | None = None,
        column: int | None = None,
        issues: Sequence[Issue] = (),
    ) -> None:
        self.source, self.key, self.message = source, key, message
        self.line, self.column = line, column
        self.issues: tuple[Issue, ...] = tuple(issues) or (
            Issue(source, key, message, line, column),
        )
        super().__init__(str(self))

    def __str__(self) -> str:
        return "\n".join(str(issue) for issue in self.issues)

    def __reduce__(self) -> tuple[object, ...]:
        # Picklable (sweeps run in worker processes): rebuild from the issues.
        return (_error_from_issues, (self.issues,))


def _error_from_issues(issues: Sequence[Issue]) -> ScenarioError:
    first = issues[0]
    return ScenarioError(
        first.source,
        first.key,
        first.message,
        line=first.line,
        column=first.column,
        issues=issues,
    )


class _Invalid(ValueError):
    """A bad value; ``at`` locates it inside the value (``"[1]"``, ``".low"``) when compound."""

    def __init__(self, message: str, at: str = "") -> None:
        super().__init__(message)
        self.at = at


_BAD: typing.Any = object()  # an invalid value, already reported


def _join(key: str, name: str) -> str:
    return f"{key}.{name}" if key else name


def _found(value: object) -> str:
    """How a TOML value is shown in a message: what was found, with its type when that helps."""
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return f"{json.dumps(value, ensure_ascii=False)} (a string)"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, dt.date | dt.time):
        return f"{value.isoformat()} (a {type(value).__name__})"
    return repr(value)


def _alternatives(options: Iterable[str]) -> str:
    quoted = [f'"{o}"' for o in options]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def _suggest(word: object, options: Iterable[str]) -> str:
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f' (did you mean "{close[0]}"?)' if close else ""


class _Checker:
    """Collects issues as the walker goes, so all of them are reported together."""

    def __init__(self, source: str, overrides: Mapping[str, object]) -> None:
        self.source = source
        self.overrides = dict(overrides)
        self.issues: list[Issue] = []

    def error(self, key: str, message: str) -> None:
        self.issues.append(Issue(self.source, key, message + self._override_note(key)))

    def _override_note(self, key: str) -> str:
        # An error at or around an overridden key names the override: the file may not have it.
        for path, value in self.overrides.items():
            if (
                path == key
                or key.startswith((path + ".", path + "["))
                or (key and path.startswith((key + ".", key + "[")))
            ):
                return f" (from override {path} = {value!r})"
        return ""

    def value(self, raw: object, key: str, convert: Callable[[object], typing.Any]) -> typing.Any:
        """``convert(raw)``, or ``_BAD`` after reporting why it is not acceptable."""
        try:
            return convert(raw)
        except ValueError as err:
            self.error(key + getattr(err, "at", ""), str(err))
            return _BAD

    def table(self, raw: object, key: str) -> dict[str, object]:
        """``raw`` as a table; a non-table is reported and read as an empty one."""
        if isinstance(raw, dict):
            return raw
        self.error(key, f"expected a table, found {_found(raw)}")
        return {}

    def section(self, parent: Mapping[str, object], name: str, key: str) -> dict[str, object]:
        return self.table(parent[name], _join(key, name)) if name in parent else {}

    def unknown(
        self, table: Mapping[str, object], key: str, allowed: Collection[str], what: str = "key"
    ) -> None:
        for name in table:
            if name not in allowed:
                self.error(
                    _join(key, name),
                    f'unknown {what} "{name}"{_suggest(name, allowed)}; '
                    f"expected one of {', '.join(allowed)}",
                )

    def fields(
        self,
        table: Mapping[str, object],
        key: str,
        spec: Mapping[str, tuple[str, Callable[[object], typing.Any]]],
        extra: Collection[str] = (),
    ) -> dict[str, typing.Any]:
        """Converted values of the keys in ``spec`` present in ``table``, by attribute name.

        Keys in ``extra`` are handled by the caller; any other key is reported as unknown.
        """
        self.unknown(table, key, [*spec, *extra])
        changes = {}
        for name, (attribute, convert) in spec.items():
            if name in table:
                converted = self.value(table[name], _join(key, name), convert)
                if converted is not _BAD:
                    changes[attribute] = converted
        return changes


# --------------------------------------------------------------------------------------------
# Value converters: raw TOML value -> config value, or ValueError saying what was expected.

Convert = Callable[[object], typing.Any]


def _options(cls: type, field: str) -> tuple[str, ...]:
    """The choices of a ``Literal`` field of a config record (so they live only in config)."""
    return typing.get_args(typing.get_type_hints(cls)[field])


def _number(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> Convert:
    if low is not None and high is not None:
        span = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        span = f" {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        span = f" {'<' if high_open else '<='} {high:g}"
    else:
        span = ""

    def convert(raw: object) -> float:
        if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
            raise ValueError(f"expected a finite number{span}, found {_found(raw)}")
        below = low is not None and (raw < low or (low_open and raw == low))
        above = high is not None and (raw > high or (high_open and raw == high))
        if below or above:
            raise ValueError(f"expected a number{span}, found {raw!r}")
        return float(raw)

    return convert


def _whole(minimum: int) -> Convert:
    def convert(raw: object) -> int:
        if isinstance(raw, bool) or not isinstance(raw, int) or raw < minimum:
            raise ValueError(f"expected a whole number >= {minimum}, found {_found(raw)}")
        return raw

    return convert


def _boolean(raw: object) -> bool:
    if not isinstance(raw, bool):
        raise ValueError(f"expected true or false, found {_found(raw)}")
    return raw


def _text(raw: object) -> str:
    if not isinstance(raw, str):
        raise ValueError(f"expected a string, found {_found(raw)}")
    return raw


def _name(raw: object) -> str:
    if not isinstance(raw, str) or not raw.strip():
        raise ValueError(f"expected a non-empty string, found {_found(raw)}")
    return raw


def _choice(options: Sequence[str]) -> Convert:
    def convert(raw: object) -> str:
        if isinstance(raw, str) and raw in options:
            return raw
        raise ValueError(
            f"expected {_alternatives(options)}, found {_found(raw)}{_suggest(raw, options)}"
        )

    return convert


def _duration(*, positive: bool = True) -> Convert:
    """A duration in ms; ``positive`` where a length is needed (a zero-length tick, failure or
    burst would stall the simulation or divide by zero)."""

    def convert(raw: object) -> int:
        ms = units.parse_duration(raw)
        if positive and ms <= 0:
            raise ValueError(f"expected a duration > 0, found {_found(raw)}")
        return ms

    return convert


def _names(vocabulary: Sequence[str], what: str) -> Convert:
    """An array of distinct names from ``vocabulary`` (a subset, in the file's order)."""

    def convert(raw: object) -> tuple[str, ...]:
        if not isinstance(raw, list | tuple):
            raise ValueError(
                f"expected an array of {what} names ({_alternatives(vocabulary)}), "
                f"found {_found(raw)}"
            )
        seen: list[str] = []
        for i, item in enumerate(raw):
            if not isinstance(item, str) or item not in vocabulary:
                raise _Invalid(
                    f"expected a {what}: {_alternatives(vocabulary)}; "
                    f"found {_found(item)}{_suggest(item, vocabulary)}",
                    at=f"[{i}]",
                )
            if item in seen:
                raise _Invalid(f'{what} "{item}" is listed twice', at=f"[{i}]")
            seen.append(item)
        return tuple(seen)

    return convert


def _range(raw: object) -> tuple[float, float]:
    if not isinstance(raw, list | tuple) or len(raw) != 2:
        raise ValueError(f"expected [low, high], an array of two numbers, found {_found(raw)}")
    low, high = (_at(f"[{i}]", _number(), value) for i, value in enumerate(raw))
    if low >= high:
        raise ValueError(f"expected low < high, found [{low:g}, {high:g}]")
    return low, high


def _at(at: str, convert: Convert, raw: object) -> typing.Any:
    """``convert(raw)`` with any error located at ``at`` inside the enclosing value."""
    try:
        return convert(raw)
    except _Invalid as err:
        raise _Invalid(str(err), at + err.at) from None
    except ValueError as err:
        raise _Invalid(str(err), at) from None


def _alpha(raw: object) -> float | None:
    if raw == "1/n":
        return None  # D-10: the step size 1/n(s,a)
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not 0 < raw <= 1:
        raise ValueError(f'expected "1/n" or a number in (0, 1], found {_found(raw)}')
    return float(raw)


def _start(raw: object) -> dt.datetime:
    if isinstance(raw, str):
        try:
            raw = dt.datetime.fromisoformat(raw)
        except ValueError:
            raise ValueError(
                f"expected a local date-time such as 2020-09-14T08:00, found {_found(raw)}"
            ) from None
    if isinstance(raw, dt.datetime):
        if raw.tzinfo is not None:
            raise ValueError(
                f"expected a local date-time without a time zone (simulated clock time), "
                f"found {raw.isoformat()}"
            )
        return raw
    if isinstance(raw, dt.date):
        return dt.datetime.combine(raw, dt.time())
    raise ValueError(f"expected a local date-time such as 2020-09-14T08:00, found {_found(raw)}")


# --------------------------------------------------------------------------------------------
# Distributions (D-5): behaviour lengths, stay lengths.

_DISTRIBUTIONS: dict[str, tuple[type, dict[str, tuple[str, Convert]]]] = {
    "fixed": (Fixed, {"value": ("value_ms", _duration())}),
    "uniform": (
        Uniform,
        {"low": ("low_ms", _duration(positive=False)), "high": ("high_ms", _duration())},
    ),
    "lognormal": (
        LogNormal,
        {"median": ("median_ms", _duration()), "sigma": ("sigma", _number(0))},
    ),
    "exponential": (Exponential, {"mean": ("mean_ms", _duration())}),
}


def _bare_duration(raw: object) -> Fixed:
    try:
        return Fixed(value_ms=_duration()(raw))
    except ValueError as err:
        raise ValueError(
            f'{err}; or a distribution table such as {{ dist = "uniform", low = "20s", '
            f'high = "60s" }} (dist: {", ".join(_DISTRIBUTIONS)})'
        ) from None


def _distribution(ck: _Checker, raw: object, key: str) -> Distribution:
    """A distribution table, or a bare duration meaning a fixed length."""
    if not isinstance(raw, dict):
        return ck.value(raw, key, _bare_duration)
    if "dist" not in raw:
        ck.error(key, f"missing dist: {_alternatives(_DISTRIBUTIONS)}")
        return _BAD
    kind = ck.value(raw["dist"], f"{key}.dist", _choice(list(_DISTRIBUTIONS)))
    if kind is _BAD:
        return _BAD
    cls, spec = _DISTRIBUTIONS[kind]
    changes = ck.fields(raw, key, spec, extra=("dist",))
    missing = [name for name in spec if name not in raw]
    if missing:
        needs = ", ".join(spec)
        ck.error(key, f"a {kind} distribution needs {needs}; missing {', '.join(missing)}")
    if missing or len(changes) < len(spec):
        return _BAD
    if kind == "uniform" and changes["low_ms"] > changes["high_ms"]:
        ck.error(
            f"{key}.low",
            f"expected low <= high, found low {units.format_duration(changes['low_ms'])} > "
            f"high {units.format_duration(changes['high_ms'])}",
        )
        return _BAD
    return cls(**changes)


# --------------------------------------------------------------------------------------------
# [model]

_MODEL_SCALARS: dict[str, tuple[str, Convert]] = {
    "tick": ("tick_ms", _duration()),
    "integrator": ("integrator", _choice(_options(Model, "integrator"))),
    "effects": ("effects", _choice(_options(Model, "effects"))),
    "drift_unit": ("drift_unit", _choice(_options(Model, "drift_unit"))),
    "stimulus_scale": ("stimulus_scale", _number(0, low_open=True)),
    "dominance": ("dominance", _choice(_options(Model, "dominance"))),
    "dominance_threshold": ("dominance_threshold", _number(0)),
    "reward_deficits": ("reward_deficits", _choice(_options(Model, "reward_deficits"))),
    "failure_time": ("failure_ms", _duration()),
    "need_rule": ("need_rule", _choice(_options(Model, "need_rule"))),
    "music_duration": ("music_on_ms", _duration()),
    "music_restart": ("music_restart", _boolean),
}

_DRIVE_FIELDS: dict[str, tuple[str, Convert]] = {
    "initial": ("initial", _number()),
    "ideal": ("ideal", _number()),
    "drift": ("drift", _number()),
    "stimuli": ("stimuli", _names(STIMULI, "stimulus")),
}

_STIMULUS_FIELDS: dict[str, tuple[str, Convert]] = {
    "gain": ("gain", _number(0)),
    "decay": ("decay", _number(0)),
}


def _with_range(
    ck: _Checker, table: Mapping[str, object], key: str, changes: dict[str, typing.Any]
) -> None:
    if "range" in table:
        bounds = ck.value(table["range"], f"{key}.range", _range)
        if bounds is not _BAD:
            changes["low"], changes["high"] = bounds


def _drive(ck: _Checker, raw: object, key: str, default: Drive) -> Drive:
    table = ck.table(raw, key)
    changes = ck.fields(table, key, _DRIVE_FIELDS, extra=("range",))
    _with_range(ck, table, key, changes)
    drive = attrs.evolve(default, **changes)
    for name in ("initial", "ideal"):
        if name in table and name not in changes:
            continue  # already reported
        value = getattr(drive, name)
        if not drive.low <= value <= drive.high:
            given = name in table
            ck.error(
                f"{key}.{name}" if given else f"{key}.range",
                f"expected {name} within the range [{drive.low:g}, {drive.high:g}], found "
                f"{value:g}" + ("" if given else f" (the default {name}: set it too)"),
            )
    return drive


def _stimulus(ck: _Checker, raw: object, key: str, default: Stimulus) -> Stimulus:
    table = ck.table(raw, key)
    changes = ck.fields(table, key, _STIMULUS_FIELDS, extra=("range",))
    _with_range(ck, table, key, changes)
    return attrs.evolve(default, **changes)


def _effects(ck: _Checker, raw: object, key: str, default: tuple[float, ...]) -> tuple[float, ...]:
    table = ck.table(raw, key)
    ck.unknown(table, key, DRIVES, what="drive")
    effects = list(default)
    for i, drive in enumerate(DRIVES):
        if drive in table:
            value = ck.value(table[drive], f"{key}.{drive}", _number())
            if value is not _BAD:
                effects[i] = value
    return tuple(effects)


def _behaviour(ck: _Checker, raw: object, key: str, default: typing.Any) -> typing.Any:
    table = ck.table(raw, key)
    changes = ck.fields(
        table, key, {"needs": ("needs", _names(STIMULI, "stimulus"))}, extra=("effects", "duration")
    )
    if "needs" in changes:
        changes["needs"] = frozenset(changes["needs"])
    if "effects" in table:
        changes["effects"] = _effects(ck, table["effects"], f"{key}.effects", default.effects)
    if "duration" in table:
        duration = _distribution(ck, table["duration"], f"{key}.duration")
        if duration is not _BAD:
            changes["duration"] = duration
    return attrs.evolve(default, **changes)


def _named(
    ck: _Checker,
    raw: object,
    key: str,
    names: Sequence[str],
    defaults: Sequence[typing.Any],
    what: str,
    parse: Callable[[_Checker, object, str, typing.Any], typing.Any],
) -> tuple[typing.Any, ...]:
    """A table of sub-tables by name (drives, stimuli, behaviours), merged in ``names`` order."""
    table = ck.table(raw, key)
    ck.unknown(table, key, names, what=what)
    return tuple(
        parse(ck, table[name], f"{key}.{name}", default) if name in table else default
        for name, default in zip(names, defaults, strict=True)
    )


def _model(ck: _Checker, table: Mapping[str, object]) -> Model:
    base = Model()
    changes = ck.fields(table, "model", _MODEL_SCALARS, extra=("drives", "stimuli", "behaviours"))
    parts = {
        "drives": (DRIVES, base.drives, "drive", _drive),
        "stimuli": (STIMULI, base.stimuli, "stimulus", _stimulus),
        "behaviours": (BEHAVIOURS, base.behaviours, "behaviour", _behaviour),
    }
    for name, (names, defaults, what, parse) in parts.items():
        if name in table:
            changes[name] = _named(ck, table[name], f"model.{name}", names, defaults, what, parse)
    return attrs.evolve(base, **changes)


# --------------------------------------------------------------------------------------------
# [learning] and [learners.<id>] (MODEL.md §7-8)

_LEARNER_FIELDS: dict[str, tuple[str, Convert]] = {
    # gamma < 1: the task never ends, so gamma = 1 would let Q-values grow without bound.
    "gamma": ("gamma", _number(0, 1, high_open=True)),
    "alpha": ("alpha", _alpha),
    "q_init": ("q_init", _number()),
    "lam": ("lam", _number(0, 1)),
    "planning_steps": ("planning_steps", _whole(0)),
    "min_samples": ("min_samples", _whole(1)),
    "kappa": ("kappa", _number(0)),
    "count_planning": ("count_planning", _boolean),
}

#: The parameters each kind has beyond gamma, alpha, q_init and exploration.
_KIND_ONLY: dict[str, tuple[str, ...]] = {
    "q_learning": (),
    "q_lambda": ("lam",),
    "dyna_q_plus": ("lam", "planning_steps", "min_samples", "kappa", "count_planning"),
}
_COMMON = ("gamma", "alpha", "q_init")

_EXPLORATION_FIELDS: dict[str, dict[str, tuple[str, Convert]]] = {
    "boltzmann": {
        "t0": ("t0", _number(0, low_open=True)),
        "dr": ("dr", _number(high=0)),  # a cooling schedule (D-9)
        "t_min": ("t_min", _number(0, low_open=True)),
    },
    "epsilon_greedy": {"epsilon": ("epsilon", _number(0, 1))},
}


def _misplaced(
    ck: _Checker,
    table: Mapping[str, object],
    key: str,
    owners: Mapping[str, Collection[str]],
    kind: str,
    noun: str,
) -> None:
    """Report keys that belong to another kind, saying which kind they belong to."""
    for name in table:
        kinds = [k for k, keys in owners.items() if name in keys]
        if kinds and kind not in kinds:
            ck.error(
                _join(key, name),
                f"{name} applies to {noun} {_alternatives(kinds)} only, not to {kind}",
            )


def _exploration(ck: _Checker, raw: object, key: str, default: Exploration) -> Exploration:
    table = ck.table(raw, key)
    kind = default.kind
    if "kind" in table:
        kind = ck.value(table["kind"], f"{key}.kind", _choice(_options(Exploration, "kind")))
        if kind is _BAD:
            return default
    owners = {k: tuple(spec) for k, spec in _EXPLORATION_FIELDS.items()}
    _misplaced(ck, table, key, owners, kind, "kind")
    others = [n for k, names in owners.items() if k != kind for n in names]
    changes = ck.fields(table, key, _EXPLORATION_FIELDS[kind], extra=("kind", *others))
    return attrs.evolve(default, kind=kind, **changes)


def _learner(ck: _Checker, raw: object, key: str, lid: str, default: Learner | None) -> Learner:
    table = ck.table(raw, key)
    kinds = _options(Learner, "kind")
    if "kind" in table:
        kind = ck.value(table["kind"], f"{key}.kind", _choice(kinds))
        if kind is _BAD:
            return _BAD
        if default is not None and kind != default.kind:
            ck.error(
                f"{key}.kind",
                f'the built-in learner {lid} is always of kind "{default.kind}"; found "{kind}": '
                f'define a new id for a variant, e.g. [learners.my_{kind}] kind = "{kind}"',
            )
            return _BAD
    elif default is not None:
        kind = default.kind
    else:
        ck.error(f"{key}.kind", f"missing: a new learner id needs kind = {_alternatives(kinds)}")
        return _BAD
    base = default if default is not None else Learner(kind=kind)
    _misplaced(ck, table, key, _KIND_ONLY, kind, "learners of kind")
    allowed = {n: _LEARNER_FIELDS[n] for n in (*_COMMON, *_KIND_ONLY[kind])}
    others = [n for n in _LEARNER_FIELDS if n not in allowed]
    changes = ck.fields(table, key, allowed, extra=("kind", "exploration", *others))
    if "exploration" in table:
        changes["exploration"] = _exploration(
            ck, table["exploration"], f"{key}.exploration", base.exploration
        )
    return attrs.evolve(base, **changes)


def _learning(
    ck: _Checker, table: Mapping[str, object], learners_table: Mapping[str, object]
) -> Learning:
    base = Learning()
    builtin = dict(base.learners)
    defined = dict(builtin)
    for lid, raw in learners_table.items():
        learner = _learner(ck, raw, f"learners.{lid}", lid, builtin.get(lid))
        if learner is not _BAD:
            defined[lid] = learner
    known = [*builtin, *(lid for lid in learners_table if lid not in builtin)]

    changes = ck.fields(
        table,
        "learning",
        {"mode": ("mode", _choice(_options(Learning, "mode")))},
        extra=("acting", "learners"),
    )
    ids: Sequence[str] = known
    if "learners" in table:
        ids = ck.value(table["learners"], "learning.learners", _names(known, "learner"))
        if ids is not _BAD and not ids:
            ck.error("learning.learners", "expected at least one learner, found an empty array")
        if ids is _BAD or not ids:
            ids = ()
    changes["learners"] = tuple((lid, defined[lid]) for lid in ids if lid in defined)
    acting = _acting(ck, table, known, ids, changes.get("mode", base.mode), base.acting)
    if acting is not _BAD:
        changes["acting"] = acting
    return attrs.evolve(base, **changes)


def _acting(
    ck: _Checker,
    table: Mapping[str, object],
    known: Sequence[str],
    ids: Sequence[str],
    mode: str,
    default: str,
) -> str:
    """The acting learner: a known id that runs (checked in shared mode only, D-13: in twins
    mode every learner acts in its own household)."""
    given = "acting" in table
    acting = ck.value(table["acting"], "learning.acting", _choice(known)) if given else default
    if acting is _BAD or mode != "shared" or not ids or acting in ids:
        return acting
    ck.error(
        "learning.acting",
        f"expected one of the learners that run ({_alternatives(ids)}), found "
        + (f'"{acting}"' if given else f'the default "{acting}": set learning.acting'),
    )
    return _BAD


# --------------------------------------------------------------------------------------------
# [[person]] (MODEL.md §10)


def _overlaps(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether two daily intervals share any instant on some day (modulo 24 h)."""
    return any(a[0] < b[1] + shift and b[0] + shift < a[1] for shift in (-units.DAY, 0, units.DAY))


def _intervals(
    ck: _Checker,
    raw: object,
    key: str,
    what: str,
    item_key: Callable[[int], str],
    item: Callable[[_Checker, object, str], typing.Any],
) -> list[tuple[int, typing.Any]]:
    """Parse a non-empty array of daily intervals; report those overlapping an earlier one.

    ``item(ck, raw, key)`` returns ``(interval_text, (start, end), payload)`` or ``_BAD``. Returns
    ``(index, parsed)`` for the valid entries that overlap no earlier one.
    """
    if not isinstance(raw, list | tuple) or not raw:
        ck.error(key, f"expected a non-empty array of {what}, found {_found(raw)}")
        return []
    kept: dict[int, typing.Any] = {}
    for j, entry in enumerate(raw):
        parsed = item(ck, entry, f"{key}[{j}]")
        if parsed is _BAD:
            continue
        clash = next((k for k, other in kept.items() if _overlaps(parsed[1], other[1])), None)
        if clash is not None:
            ck.error(
                item_key(j),
                f'expected {what} that do not overlap (modulo 24 h), found "{parsed[0]}", '
                f'which overlaps {key}[{clash}] ("{kept[clash][0]}")',
            )
            continue
        kept[j] = parsed
    return list(kept.items())


def _visit(ck: _Checker, raw: object, key: str) -> typing.Any:
    span = ck.value(raw, key, units.parse_interval)
    return _BAD if span is _BAD else (raw, span, None)


def _scripted(ck: _Checker, table: Mapping[str, object], key: str) -> Scripted:
    changes: dict[str, typing.Any] = {}
    if "jitter" in table:
        jitter = ck.value(table["jitter"], f"{key}.jitter", _duration(positive=False))
        if jitter is not _BAD:
            changes["jitter_ms"] = jitter
    visits = _intervals(
        ck,
        table["visits"],
        f"{key}.visits",
        "visits",
        lambda j: f"{key}.visits[{j}]",
        _visit,
    )
    spans = sorted(span for _, (_, span, _) in visits)
    return Scripted(visits=tuple(Visit(s, e) for s, e in spans), **changes)


def _window(ck: _Checker, raw: object, key: str) -> typing.Any:
    table = ck.table(raw, key)
    ck.unknown(table, key, ("between", "per_hour"))
    missing = [name for name in ("between", "per_hour") if name not in table]
    if missing:
        ck.error(
            key,
            f'expected {{ between = "HH:MM-HH:MM", per_hour = <rate> }}, '
            f"missing {', '.join(missing)}",
        )
        return _BAD
    span = ck.value(table["between"], f"{key}.between", units.parse_interval)
    rate = ck.value(table["per_hour"], f"{key}.per_hour", _number(0))
    return _BAD if _BAD in (span, rate) else (table["between"], span, rate)


def _poisson(ck: _Checker, table: Mapping[str, object], key: str) -> Poisson:
    changes: dict[str, typing.Any] = {}
    if "stay" in table:
        stay = _distribution(ck, table["stay"], f"{key}.stay")
        if stay is not _BAD:
            changes["stay"] = stay
    windows = _intervals(
        ck,
        table["arrivals"],
        f"{key}.arrivals",
        "arrival windows",
        lambda j: f"{key}.arrivals[{j}].between",
        _window,
    )
    rates = sorted((span, rate) for _, (_, span, rate) in windows)
    return Poisson(arrivals=tuple(RateWindow(s, e, r) for (s, e), r in rates), **changes)


_PERSON_KEYS = ("name", "visits", "jitter", "arrivals", "stay")


def _person(ck: _Checker, raw: object, key: str) -> Person:
    table = ck.table(raw, key)
    ck.unknown(table, key, _PERSON_KEYS)
    name = _BAD
    if "name" in table:
        name = ck.value(table["name"], f"{key}.name", _name)
    else:
        ck.error(f"{key}.name", "missing: every person needs a non-empty name")
    scripted, poisson = "visits" in table, "arrivals" in table
    if scripted and poisson:
        ck.error(key, "expected visits (scripted) or arrivals (Poisson), never both")
        return _BAD
    if not (scripted or poisson):
        ck.error(key, "expected visits (a daily script) or arrivals (Poisson arrivals)")
        return _BAD
    wrong = ("stay",) if scripted else ("jitter",)
    other = "Poisson people (arrivals)" if scripted else "scripted people (visits)"
    for extra in (k for k in wrong if k in table):
        ck.error(f"{key}.{extra}", f"{extra} applies to {other} only")
    schedule = _scripted(ck, table, key) if scripted else _poisson(ck, table, key)
    return _BAD if name is _BAD else Person(name=name, schedule=schedule)


def _people(ck: _Checker, raw: object) -> tuple[Person, ...]:
    if not isinstance(raw, list | tuple):
        ck.error("person", f"expected an array of tables [[person]], found {_found(raw)}")
        return ()
    people: list[Person] = []
    first_with: dict[str, int] = {}
    for i, entry in enumerate(raw):
        person = _person(ck, entry, f"person[{i}]")
        if person is _BAD:
            continue
        if person.name in first_with:
            ck.error(
                f"person[{i}].name",
                f'expected a unique name, found "{person.name}", '
                f"already used by person[{first_with[person.name]}]",
            )
            continue
        first_with[person.name] = i
        people.append(person)
    return tuple(people)


# --------------------------------------------------------------------------------------------
# [perception], [metrics] and the top level

_SENSOR_FIELDS: dict[str, tuple[str, Convert]] = {
    "miss_rate": ("miss_rate", _number(0, 1, high_open=True)),
    "miss_length": ("miss_ms", _duration()),
    "false_rate": ("false_rate", _number(0, 1, high_open=True)),
    "false_length": ("false_ms", _duration()),
}


def _perception(ck: _Checker, table: Mapping[str, object]) -> Perception:
    base = Perception()
    sensors = [f.name for f in attrs.fields(Perception)]
    ck.unknown(table, "perception", sensors, what="sensor")
    changes = {}
    for sensor in sensors:
        if sensor in table:
            key = f"perception.{sensor}"
            fields = ck.fields(ck.table(table[sensor], key), key, _SENSOR_FIELDS)
            changes[sensor] = attrs.evolve(getattr(base, sensor), **fields)
    return attrs.evolve(base, **changes)


_METRICS_FIELDS: dict[str, tuple[str, Convert]] = {
    "sample_every": ("sample_ms", _duration()),
    "window": ("window_ms", _duration()),
}

_TRACE_FIELDS: dict[str, tuple[str, Convert]] = {
    "qtable_every": ("qtable_every_ms", _duration()),
    "drives_hz": ("drives_hz", _number(0, 1000 / Model().tick_ms)),
    "flush_every": ("flush_every_ms", _duration()),
}

_TOP_FIELDS: dict[str, tuple[str, Convert]] = {
    "name": ("name", _name),
    "description": ("description", _text),
    "start": ("start", _start),
    "duration": ("duration_ms", _duration()),
}
_SECTIONS = ("model", "learning", "learners", "person", "perception", "metrics", "trace")


def _check_window(ck: _Checker, given: bool, scenario: Scenario) -> None:
    """A window set explicitly must fit in the run. The default window on a shorter run is not
    an error: both windows then cover the whole run (short trial runs need no extra setting)."""
    window, duration = scenario.metrics.window_ms, scenario.duration_ms
    if given and window > duration:
        ck.error(
            "metrics.window",
            f"expected a window no longer than the duration ({units.format_duration(duration)}), "
            f"found {units.format_duration(window)}",
        )


def _scenario(ck: _Checker, raw: Mapping[str, object], default_name: str) -> Scenario:
    changes = ck.fields(raw, "", _TOP_FIELDS, extra=_SECTIONS)
    bad_duration = "duration" in raw and "duration_ms" not in changes
    changes.setdefault("name", default_name)
    changes["model"] = _model(ck, ck.section(raw, "model", ""))
    changes["learning"] = _learning(
        ck, ck.section(raw, "learning", ""), ck.section(raw, "learners", "")
    )
    if "person" in raw:
        changes["people"] = _people(ck, raw["person"])
    changes["perception"] = _perception(ck, ck.section(raw, "perception", ""))
    metrics = ck.section(raw, "metrics", "")
    metric_fields = ck.fields(metrics, "metrics", _METRICS_FIELDS)
    changes["metrics"] = attrs.evolve(Metrics(), **metric_fields)
    trace = ck.section(raw, "trace", "")
    changes["trace"] = attrs.evolve(Trace(), **ck.fields(trace, "trace", _TRACE_FIELDS))
    scenario = Scenario(**changes)
    bad_window = "window" in metrics and "window_ms" not in metric_fields
    if not (bad_duration or bad_window):
        _check_window(ck, "window" in metrics, scenario)
    return scenario


# --------------------------------------------------------------------------------------------
# Overrides: dotted key paths set on the raw TOML before it is checked.

_SEGMENT = re.compile(r"([^.\[\]]+)((?:\[\d+\])*)")


def _path_tokens(path: str) -> list[str | int]:
    tokens: list[str | int] = []
    for part in path.split("."):
        match = _SEGMENT.fullmatch(part)
        if match is None:
            raise ValueError(
                'expected a dotted key path such as "perception.user.miss_rate" or '
                '"person[0].jitter"'
            )
        tokens.append(match.group(1))
        tokens.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return tokens


def _set_path(raw: dict[str, object], path: str, value: object) -> None:
    """Set ``value`` at ``path`` in ``raw``, creating missing tables (not array entries)."""
    tokens = _path_tokens(path)
    node: typing.Any = raw
    shown = ""
    for token, following in zip(tokens, [*tokens[1:], None], strict=True):
        if isinstance(token, int):
            if not isinstance(node, list) or not 0 <= token < len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ValueError(f"{shown} has {size} entries, no [{token}]")
            shown += f"[{token}]"
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{shown} is not a table, so it has no key {token}")
            if following is not None and token not in node:
                node[token] = [] if isinstance(following, int) else {}
            shown = _join(shown, token)
        if following is None:
            node[token] = copy.deepcopy(value)
        else:
            node = node[token]


def _apply_overrides(ck: _Checker, raw: dict[str, object]) -> None:
    for path, value in ck.overrides.items():
        try:
            _set_path(raw, path, value)
        except ValueError as err:
            ck.issues.append(
                Issue(ck.source, path, f"cannot apply override {path} = {value!r}: {err}")
            )


# --------------------------------------------------------------------------------------------
# Entry points

_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")


def _syntax_error(source: str, text: str, err: tomllib.TOMLDecodeError) -> ScenarioError:
    message = str(err)
    match = _TOML_POSITION.search(message)
    if match:
        line, column = int(match.group(1)), int(match.group(2))
        message = message[: match.start()]
    else:  # "(at end of document)"
        message = message.replace(" (at end of document)", " at the end of the file")
        line, column = text.count("\n") + 1, len(text) - text.rfind("\n")
    return ScenarioError(source, "", f"invalid TOML: {message}", line=line, column=column)


def parse_scenario(
    text: str, source: str, overrides: Mapping[str, object] | None = None
) -> Scenario:
    """The scenario in TOML ``text`` (read from ``source``, which names it in errors and gives
    the default name), with ``overrides`` (dotted key paths) applied before checking.

    Raises :class:`ScenarioError` listing every problem found.
    """
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise _syntax_error(source, text, err) from None
    ck = _Checker(source, overrides or {})
    _apply_overrides(ck, raw)
    scenario = _scenario(ck, raw, Path(source).stem)
    if ck.issues:
        raise _error_from_issues(ck.issues)
    return attrs.evolve(scenario, source_path=source, source_text=text)


def load_scenario(path: str | Path, overrides: Mapping[str, object] | None = None) -> Scenario:
    """The scenario in the TOML file at ``path`` (see :func:`parse_scenario`)."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ScenarioError(source, "", f"cannot read the scenario file: {err}") from None
    return parse_scenario(text, source, overrides)
