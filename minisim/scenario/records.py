"""``[perception]``, ``[metrics]`` and ``[trace]``: the flat sections (docs/model.md §9-10), each a
table of scalars merged onto its config record."""

from __future__ import annotations

from collections.abc import Mapping

import attrs

from minisim import units
from minisim.model.config import Metrics, Model, Perception, Scenario, Trace
from minisim.scenario import convert as cv
from minisim.scenario.checker import Checker

__all__ = [
    "METRICS_FIELDS",
    "SENSOR_FIELDS",
    "TRACE_FIELDS",
    "check_window",
    "metrics",
    "perception",
    "trace",
]

SENSOR_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    "miss_rate": ("miss_rate", cv.number(0, 1, high_open=True)),
    "miss_length": ("miss_ms", cv.duration()),
    "false_rate": ("false_rate", cv.number(0, 1, high_open=True)),
    "false_length": ("false_ms", cv.duration()),
}

METRICS_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    "sample_every": ("sample_ms", cv.duration()),
    "window": ("window_ms", cv.duration()),
    "warmup": ("warmup_ms", cv.duration(positive=False)),
    "judge_households": ("judge_households", cv.whole(0, 1000)),
    "judge_duration": ("judge_ms", cv.duration()),
}

TRACE_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    "qtable_every": ("qtable_every_ms", cv.duration(minimum_ms=1000)),
    "drives_hz": ("drives_hz", cv.number(0, 1000 / Model().tick_ms)),
    "flush_every": ("flush_every_ms", cv.duration(minimum_ms=1000)),
}


def perception(ck: Checker, table: Mapping[str, object]) -> Perception:
    """``[perception.<sensor>]`` tables, each merged onto that sensor's defaults."""
    base = Perception()
    sensors = [f.name for f in attrs.fields(Perception)]
    ck.unknown(table, "perception", sensors, what="sensor")
    changes = {}
    for sensor in sensors:
        if sensor in table:
            key = f"perception.{sensor}"
            fields = ck.fields(ck.table(table[sensor], key), key, SENSOR_FIELDS)
            changes[sensor] = attrs.evolve(getattr(base, sensor), **fields)
    return attrs.evolve(base, **changes)


def metrics(ck: Checker, table: Mapping[str, object]) -> tuple[Metrics, bool]:
    """``[metrics]`` merged onto the defaults, and whether its ``window`` (if given) is valid."""
    fields = ck.fields(table, "metrics", METRICS_FIELDS)
    return attrs.evolve(Metrics(), **fields), "window" not in table or "window_ms" in fields


def trace(ck: Checker, table: Mapping[str, object]) -> Trace:
    """``[trace]`` merged onto the defaults."""
    return attrs.evolve(Trace(), **ck.fields(table, "trace", TRACE_FIELDS))


def check_window(ck: Checker, given: bool, scenario: Scenario) -> None:
    """A window set explicitly must fit in the run. The default window on a shorter run is not
    an error: both windows then cover the whole run (short trial runs need no extra setting)."""
    window, duration = scenario.metrics.window_ms, scenario.duration_ms
    if given and window > duration:
        ck.error(
            "metrics.window",
            f"expected a window no longer than the duration ({units.format_duration(duration)}), "
            f"found {units.format_duration(window)}",
        )
