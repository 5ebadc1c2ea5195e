"""Calibration files: TOML in, one checked :class:`Calibration` out.

A calibration names a base scenario, fixed overrides (``[set]``), the free parameters with their
ranges (``[parameters]``, one table per dotted scenario key), the paper's claims used as
*targets* and those *held out* for validation (by the ids of ``claims.json``), the households
the search runs on and its budget. The format is documented key by key in
``scenarios/calibrations/README.md``.

Everything is checked before any run: the file's own keys, then the scenario with every
parameter at both ends of its range (so a range the model cannot take is reported up front,
located in the calibration file).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import attrs

from minisim import units
from minisim.model.config import Scenario
from minisim.scenario import ScenarioError, load_scenario
from minisim.scenario.checker import Checker, found
from minisim.scenario.errors import error_from_issues
from minisim.scenario.toml_text import read_file, read_table
from minisim.studies.reproduction.claims import CLAIM_IDS, paper_interval
from minisim.studies.sweep.file import flatten_keys, named

__all__ = ["CLAIMS", "Calibration", "CalibrationError", "Parameter", "load_calibration"]

#: Every claim id, in the reproduction's table order.
CLAIMS = tuple(CLAIM_IDS.values())
_TOP = ("name", "description", "scenario")
_TABLES = ("set", "parameters", "targets", "validation", "search")
#: Households per point and for validation: every point runs on all the search seeds (the
#: shipped file: 10, validation 20), so 1,000 is far above any use.
MAX_SEEDS = 1_000
#: Points of the search (the shipped file: 48; Nelder–Mead over a few parameters settles in
#: hundreds): 10,000 is the most that the run limit below allows at the least seeds (2).
MAX_POINTS = 10_000
#: The searches after the design: scipy's Nelder-Mead (a few parameters), or Optuna's TPE
#: (five or more: docs/model.md §13), asked ``batch`` points at a time.
METHODS = ("nelder-mead", "tpe")
MAX_BATCH = 256
#: A calibration runs ``budget * seeds`` simulations, and keeps every run's row (its summary,
#: about 90 KB in memory for the five-day house) for the whole search: 20,000 runs are about
#: 2 GB and three hours on 2 cores, 40 times the shipped file's 480. More is a typo, not a plan.
MAX_RUNS = 20_000


class CalibrationError(ScenarioError):
    """A calibration file that cannot be used, with every problem found."""


@attrs.frozen
class Parameter:
    """One free parameter: a dotted scenario key and its range (ms for a duration).

    ``log``: searched on a log scale (a factor such as ``duration_scale``)."""

    key: str
    low: float
    high: float
    duration: bool = False
    log: bool = False

    def at(self, u: float) -> float:
        """The value at ``u`` in [0, 1] of the range (whole ms for a duration)."""
        u = min(1.0, max(0.0, u))
        if self.log:
            x = math.exp(math.log(self.low) + u * (math.log(self.high) - math.log(self.low)))
        else:
            x = self.low + u * (self.high - self.low)
        return float(round(x)) if self.duration else float(f"{x:.6g}")

    def position(self, x: float) -> float:
        """Where ``x`` lies in the range, in [0, 1] (the inverse of :meth:`at`)."""
        if self.high == self.low:
            return 0.0
        if self.log:
            return (math.log(x) - math.log(self.low)) / (math.log(self.high) - math.log(self.low))
        return (x - self.low) / (self.high - self.low)

    def override(self, x: float) -> object:
        """The scenario override for value ``x``: a duration as a string of whole ms."""
        return f"{int(x)}ms" if self.duration else x

    def text(self, x: float) -> str:
        return units.format_duration(int(x)) if self.duration else f"{x:g}"


@attrs.frozen
class Calibration:
    """A checked calibration file."""

    name: str
    description: str
    source: str
    scenario_path: Path
    fixed: Mapping[str, Any]
    parameters: tuple[Parameter, ...]
    targets: tuple[str, ...]
    #: Per target, the band its mean must lie in: the paper's figure unless the file gives one.
    bands: Mapping[str, tuple[float, float]]
    weights: Mapping[str, float]
    priority: tuple[str, ...]
    held_out: tuple[str, ...]
    seeds: tuple[int, ...]
    validation_seeds: tuple[int, ...]
    initial: int
    budget: int
    design_seed: int
    base: Scenario = attrs.field(repr=False, eq=False)
    method: str = "nelder-mead"
    batch: int = 8

    def overrides(self, values: Mapping[str, float]) -> dict[str, Any]:
        """The scenario overrides of one point (``values`` by parameter key; a parameter left
        out keeps the base scenario's value, so ``{}`` is the base scenario with [set])."""
        out = dict(self.fixed)
        for p in self.parameters:
            if p.key in values:
                out[p.key] = p.override(values[p.key])
        return out


def band(text: object) -> tuple[float, float] | None:
    """A band as the paper writes figures: ``"< 30"``, ``"60-85"``, ``"> 0.015"``, a number, or a
    two-number array ``[low, high]``."""
    if isinstance(text, list):
        if len(text) == 2 and all(isinstance(x, int | float) for x in text) and text[0] <= text[1]:
            return float(text[0]), float(text[1])
        return None
    if isinstance(text, bool) or not isinstance(text, str | int | float):
        return None
    try:
        return paper_interval(text)
    except ValueError:
        return None


def _claim_list(ck: Checker, value: object, key: str) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
        ck.error(key, f"expected an array of claim ids, found {found(value)}")
        return []
    out = []
    for i, claim in enumerate(value):
        if claim not in CLAIMS:
            ck.error(f"{key}[{i}]", f"unknown claim {claim!r}; the claims are {', '.join(CLAIMS)}")
        elif claim in out:
            ck.error(f"{key}[{i}]", f"{claim!r} is listed twice")
        else:
            out.append(claim)
    return out


#: The largest first seed: its households' seeds stay 63-bit integers (``minisim run --seed``).
MAX_FIRST_SEED = 2**63 - 1 - MAX_SEEDS
#: The largest design seed: the Sobol design's and Optuna's sampler seed a 32-bit generator.
MAX_DESIGN_SEED = 2**32 - 1


def _int(
    ck: Checker, table: Mapping[str, Any], key: str, default: int, minimum: int, maximum: int
) -> int:
    value = table.get(key.rsplit(".", 1)[-1], default)
    bad = isinstance(value, bool) or not isinstance(value, int)
    if bad or not minimum <= value <= maximum:
        ck.error(key, f"expected an integer from {minimum} to {maximum:,}, found {found(value)}")
        return default
    return value


def _count(
    ck: Checker, table: Mapping[str, Any], key: str, default: int, low: int, high: int
) -> int:
    """A count from ``low`` to ``high`` (the default, after reporting, when it is not one)."""
    value = ck.count(table.get(key.rsplit(".", 1)[-1], default), key, low, high)
    return default if value is None else value


def _parameter(ck: Checker, key: str, raw: object, where: str) -> Parameter | None:
    if not isinstance(raw, dict):
        ck.error(
            where, f'expected a table such as {{ low = "0.2s", high = "1s" }}, found {found(raw)}'
        )
        return None
    ck.unknown(raw, where, ("low", "high", "log"))
    ends = {}
    duration = isinstance(raw.get("low"), str) or isinstance(raw.get("high"), str)
    for end in ("low", "high"):
        value = raw.get(end)
        if value is None:
            ck.error(where, f"missing {end}: the range's {end} end")
            continue
        if duration:
            try:
                ends[end] = float(units.parse_duration(value))
            except ValueError as exc:
                ck.error(f"{where}.{end}", f"expected a duration like the other end, {exc}")
        elif isinstance(value, bool) or not isinstance(value, int | float):
            ck.error(f"{where}.{end}", f"expected a number, found {found(value)}")
        elif not math.isfinite(value):
            ck.error(f"{where}.{end}", f"expected a finite number, found {value!r}")
        else:
            ends[end] = float(value)
    log = raw.get("log", False)
    if not isinstance(log, bool):
        ck.error(f"{where}.log", f"expected true or false, found {found(log)}")
        log = False
    if len(ends) < 2:
        return None
    if not ends["low"] < ends["high"]:
        ck.error(where, f"expected low < high, found {ends['low']:g} and {ends['high']:g}")
        return None
    if log and ends["low"] <= 0:
        ck.error(f"{where}.log", "a log-scale range must be positive")
        return None
    return Parameter(key, ends["low"], ends["high"], duration=duration, log=log)


#: Keys of a scenario file: given one, say so rather than list every key as unknown.
_SCENARIO_KEYS = ("person", "model", "learners", "learning", "perception", "start", "duration")


def _parse(ck: Checker, raw: dict[str, Any], path: Path) -> dict[str, Any]:
    if "parameters" not in raw and any(k in raw for k in _SCENARIO_KEYS):
        ck.error(
            "",
            "this is a scenario file, not a calibration file; a calibration file names its "
            'scenario (scenario = "...") and the parameters and claims to fit '
            "(scenarios/calibrations/README.md)",
        )
        return {}
    ck.unknown(raw, "", (*_TOP, *_TABLES))
    out: dict[str, Any] = named(ck, raw, path)
    scenario = raw.get("scenario")
    if not isinstance(scenario, str) or not scenario:
        ck.error("scenario", f"expected the base scenario's path, found {found(scenario)}")
    else:
        out["scenario"] = path.parent / scenario
    tables: dict[str, dict[str, Any]] = {}
    for table in _TABLES:
        value = raw.get(table, {})
        if not isinstance(value, dict):
            ck.error(table, f"expected a table, found {found(value)}")
            value = {}
        tables[table] = value
    out["fixed"] = dict(flatten_keys(tables["set"]))
    parameters = []
    for key, spec in tables["parameters"].items():
        p = _parameter(ck, key, spec, f'parameters."{key}"')
        if p is not None:
            if key in out["fixed"]:
                ck.error(f'parameters."{key}"', "also fixed in [set]: give it once")
            parameters.append(p)
    if not tables["parameters"]:
        ck.error("parameters", 'missing: at least one free parameter, e.g. "model.drift_per"')
    out["parameters"] = parameters

    targets_table = tables["targets"]
    ck.unknown(targets_table, "targets", ("claims", "priority", "bands", "weights"))
    targets = _claim_list(ck, targets_table.get("claims"), "targets.claims")
    if "claims" in targets_table and not targets and not ck.issues:
        ck.error("targets.claims", "expected at least one claim")
    if "claims" not in targets_table:
        ck.error("targets.claims", 'missing: the claims to fit, e.g. ["fig8b_learnt"]')
    out["targets"] = targets
    bands = {}
    given = targets_table.get("bands", {})
    if not isinstance(given, dict):
        ck.error("targets.bands", f"expected a table of claim id = band, found {found(given)}")
        given = {}
    for claim in targets:
        if claim in given:
            b = band(given[claim])
            if b is None:
                ck.error(
                    f"targets.bands.{claim}",
                    f'expected a band such as "< 30", "60-85" or [60, 85], found '
                    f"{found(given[claim])}",
                )
                continue
        else:
            from minisim.studies.reproduction.claims import PAPER_FIGURES

            b = band(PAPER_FIGURES[claim])
        bands[claim] = b
    for claim in given:
        if claim not in targets:
            ck.error(f"targets.bands.{claim}", "not a target: list it in targets.claims")
    weights = {c: 1.0 for c in targets}
    given_w = targets_table.get("weights", {})
    if not isinstance(given_w, dict):
        ck.error(
            "targets.weights", f"expected a table of claim id = weight, found {found(given_w)}"
        )
        given_w = {}
    for claim, w in given_w.items():
        if claim not in targets:
            ck.error(f"targets.weights.{claim}", "not a target: list it in targets.claims")
        elif isinstance(w, bool) or not isinstance(w, int | float) or not 0 < w <= 1e6:
            ck.error(f"targets.weights.{claim}", f"expected a number in (0, 1e6], found {found(w)}")
        else:
            weights[claim] = float(w)
    out["bands"], out["weights"] = bands, weights
    if "priority" in targets_table:
        priority = _claim_list(ck, targets_table["priority"], "targets.priority")
        for i, claim in enumerate(priority):
            if claim not in targets:
                ck.error(f"targets.priority[{i}]", f"{claim!r} is not a target")
    else:
        priority = list(targets)
    out["priority"] = priority

    validation = tables["validation"]
    ck.unknown(validation, "validation", ("claims", "seeds", "first_seed"))
    if "claims" in validation:
        held = _claim_list(ck, validation["claims"], "validation.claims")
        for i, claim in enumerate(held):
            if claim in targets:
                ck.error(
                    f"validation.claims[{i}]",
                    f"{claim!r} is a target: a claim the search fitted cannot validate it",
                )
    else:
        held = [c for c in CLAIMS if c not in targets]
    out["held_out"] = held
    n_valid = _count(ck, validation, "validation.seeds", 20, 2, MAX_SEEDS)
    first_valid = _int(ck, validation, "validation.first_seed", 1000, 0, MAX_FIRST_SEED)

    search = tables["search"]
    ck.unknown(
        search,
        "search",
        ("seeds", "first_seed", "initial", "budget", "design_seed", "method", "batch"),
    )
    method = search.get("method", "nelder-mead")
    if method not in METHODS:
        ck.error(
            "search.method",
            f"expected one of {', '.join(repr(m) for m in METHODS)}, found {method!r}",
        )
    out["method"] = method if method in METHODS else "nelder-mead"
    out["batch"] = _count(ck, search, "search.batch", 8, 1, MAX_BATCH)
    n_seeds = _count(ck, search, "search.seeds", 8, 2, MAX_SEEDS)
    first_seed = _int(ck, search, "search.first_seed", 0, 0, MAX_FIRST_SEED)
    initial = _count(ck, search, "search.initial", 16, 1, MAX_POINTS)
    budget = _count(ck, search, "search.budget", 48, 1, MAX_POINTS)
    if budget < initial:
        ck.error("search.budget", f"expected at least search.initial ({initial}), found {budget}")
    if budget * n_seeds > MAX_RUNS:
        ck.error(
            "search.budget",
            f"expected at most {MAX_RUNS:,} runs (budget x search.seeds), found {budget:,} "
            f"points x {n_seeds:,} seeds = {budget * n_seeds:,} runs",
        )
    out["design_seed"] = _int(ck, search, "search.design_seed", 0, 0, MAX_DESIGN_SEED)
    seeds = tuple(range(first_seed, first_seed + n_seeds))
    valid = tuple(range(first_valid, first_valid + n_valid))
    if set(seeds) & set(valid):
        ck.error(
            "validation.first_seed",
            f"the validation seeds {valid[0]}..{valid[-1]} overlap the search seeds "
            f"{seeds[0]}..{seeds[-1]}: validation must be on households the search never saw",
        )
    out.update(seeds=seeds, validation_seeds=valid, initial=initial, budget=budget)
    return out


def parse_calibration(text: str, source: str | Path) -> Calibration:
    """The calibration in TOML ``text`` read from ``source``; raises :class:`CalibrationError`
    listing every problem, as ``<file>: <key>: <message>``."""
    source_path = Path(source)
    raw = read_table(text, source, CalibrationError)
    ck = Checker(str(source))
    parsed = _parse(ck, raw, source_path)
    if ck.issues:
        raise error_from_issues(ck.issues, CalibrationError)
    base = _check_scenario(ck, parsed)
    if ck.issues or base is None:
        raise error_from_issues(ck.issues, CalibrationError)
    return Calibration(
        name=parsed["name"],
        description=parsed["description"],
        source=str(source),
        scenario_path=parsed["scenario"],
        fixed=parsed["fixed"],
        parameters=tuple(parsed["parameters"]),
        targets=tuple(parsed["targets"]),
        bands=parsed["bands"],
        weights=parsed["weights"],
        priority=tuple(parsed["priority"]),
        held_out=tuple(parsed["held_out"]),
        seeds=parsed["seeds"],
        validation_seeds=parsed["validation_seeds"],
        initial=parsed["initial"],
        budget=parsed["budget"],
        design_seed=parsed["design_seed"],
        base=base,
        method=parsed["method"],
        batch=parsed["batch"],
    )


def _check_scenario(ck: Checker, parsed: dict[str, Any]) -> Scenario | None:
    """The base scenario with [set], then with every parameter at each end of its range."""
    path: Path = parsed["scenario"]
    try:
        base = load_scenario(path, parsed["fixed"])
    except ScenarioError as err:
        for issue in err.issues:
            ck.error("scenario" if not issue.override else f'set."{issue.override}"', str(issue))
        return None
    for p in parsed["parameters"]:
        for end, x in (("low", p.low), ("high", p.high)):
            try:
                load_scenario(path, {**parsed["fixed"], p.key: p.override(x)})
            except ScenarioError as err:
                first = err.issues[0]
                ck.error(
                    f'parameters."{p.key}".{end}',
                    f"the scenario rejects this value: {first.without_note()}",
                )
    return base


def load_calibration(path: str | Path) -> Calibration:
    """The calibration file at ``path`` (see :func:`parse_calibration`)."""
    return parse_calibration(read_file(path, CalibrationError, "calibration file"), path)
