"""``[model]``: the robot's equations (docs/model.md §1-6), merged key by key onto :class:`Model`.

Drives, stimuli and behaviours are tables *by name* (``[model.drives.boredom]``), not by
position, and a partial table keeps the defaults of the keys it omits.
"""

from __future__ import annotations

import typing
from collections.abc import Callable, Mapping, Sequence

import attrs

from minisim.model.config import Drive, Model, Stimulus
from minisim.model.spaces import BEHAVIOURS, DRIVES, STIMULI
from minisim.scenario import convert as cv
from minisim.scenario.checker import BAD, Checker

__all__ = ["DRIVE_FIELDS", "MODEL_SCALARS", "STIMULUS_FIELDS", "model"]

MODEL_SCALARS: dict[str, tuple[str, cv.Convert]] = {
    "tick": ("tick_ms", cv.duration()),
    "integrator": ("integrator", cv.choice(cv.options(Model, "integrator"))),  # D-1
    "effects": ("effects", cv.choice(cv.options(Model, "effects"))),  # D-4
    "drift_unit": ("drift_per_ms", cv.mapped({"tick": None, "second": 1000})),  # D-16
    "drift_per": ("drift_per_ms", cv.duration()),  # D-18
    "stimulus_scale": ("stimulus_scale", cv.number(0, low_open=True)),  # D-2
    "dominance": ("dominance", cv.choice(cv.options(Model, "dominance"))),  # D-3
    "dominance_threshold": ("dominance_threshold", cv.number(0)),
    "reward_deficits": ("reward_deficits", cv.choice(cv.options(Model, "reward_deficits"))),
    "failure_time": ("failure_ms", cv.duration()),  # D-6
    "need_rule": ("need_rule", cv.choice(cv.options(Model, "need_rule"))),  # D-6
    "track_hold": ("track_hold_ms", cv.duration(positive=False)),  # D-19
    "duration_scale": ("duration_scale", cv.number(0, 1000, low_open=True)),  # D-20
    "music_duration": ("music_on_ms", cv.duration()),  # D-7
    "music_restart": ("music_restart", cv.boolean),  # D-7
}

DRIVE_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    "initial": ("initial", cv.number()),
    "ideal": ("ideal", cv.number()),
    "drift": ("drift", cv.number()),
    "stimuli": ("stimuli", cv.names(STIMULI, "stimulus")),
}

STIMULUS_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    "gain": ("gain", cv.number(0)),
    "decay": ("decay", cv.number(0)),
}


def _with_range(
    ck: Checker, table: Mapping[str, object], key: str, changes: dict[str, typing.Any]
) -> None:
    if "range" in table:
        bounds = ck.value(table["range"], f"{key}.range", cv.span)
        if bounds is not BAD:
            changes["low"], changes["high"] = bounds


def _drive(ck: Checker, raw: object, key: str, default: Drive) -> Drive:
    table = ck.table(raw, key)
    changes = ck.fields(table, key, DRIVE_FIELDS, extra=("range",))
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


def _stimulus(ck: Checker, raw: object, key: str, default: Stimulus) -> Stimulus:
    table = ck.table(raw, key)
    changes = ck.fields(table, key, STIMULUS_FIELDS, extra=("range",))
    _with_range(ck, table, key, changes)
    return attrs.evolve(default, **changes)


def _effects(ck: Checker, raw: object, key: str, default: tuple[float, ...]) -> tuple[float, ...]:
    table = ck.table(raw, key)
    ck.unknown(table, key, DRIVES, what="drive")
    effects = list(default)
    for i, drive in enumerate(DRIVES):
        if drive in table:
            value = ck.value(table[drive], f"{key}.{drive}", cv.number())
            if value is not BAD:
                effects[i] = value
    return tuple(effects)


def _behaviour(ck: Checker, raw: object, key: str, default: typing.Any) -> typing.Any:
    table = ck.table(raw, key)
    changes = ck.fields(
        table,
        key,
        {"needs": ("needs", cv.names(STIMULI, "stimulus"))},
        extra=("effects", "duration"),
    )
    if "needs" in changes:
        changes["needs"] = frozenset(changes["needs"])
    if "effects" in table:
        changes["effects"] = _effects(ck, table["effects"], f"{key}.effects", default.effects)
    if "duration" in table:
        length = cv.distribution(ck, table["duration"], f"{key}.duration")  # D-5
        if length is not BAD:
            changes["duration"] = length
    return attrs.evolve(default, **changes)


def _named(
    ck: Checker,
    raw: object,
    key: str,
    names: Sequence[str],
    defaults: Sequence[typing.Any],
    what: str,
    parse: Callable[[Checker, object, str, typing.Any], typing.Any],
) -> tuple[typing.Any, ...]:
    """A table of sub-tables by name (drives, stimuli, behaviours), merged in ``names`` order."""
    table = ck.table(raw, key)
    ck.unknown(table, key, names, what=what)
    return tuple(
        parse(ck, table[name], f"{key}.{name}", default) if name in table else default
        for name, default in zip(names, defaults, strict=True)
    )


def model(ck: Checker, table: Mapping[str, object]) -> Model:
    """The ``[model]`` table merged onto docs/model.md's defaults."""
    base = Model()
    changes = ck.fields(table, "model", MODEL_SCALARS, extra=("drives", "stimuli", "behaviours"))
    if "drift_unit" in table and "drift_per" in table:
        ck.error(
            "model.drift_per",
            'expected one of drift_per and drift_unit (drift_unit = "second" is drift_per = '
            '"1s"), found both',
        )
    parts = {
        "drives": (DRIVES, base.drives, "drive", _drive),
        "stimuli": (STIMULI, base.stimuli, "stimulus", _stimulus),
        "behaviours": (BEHAVIOURS, base.behaviours, "behaviour", _behaviour),
    }
    for name, (names, defaults, what, parse) in parts.items():
        if name in table:
            changes[name] = _named(ck, table[name], f"model.{name}", names, defaults, what, parse)
    return attrs.evolve(base, **changes)
