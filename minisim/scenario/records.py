"""``[perception]``, ``[metrics]`` and ``[trace]``: the flat sections (docs/model.md §9-10), each a
table of scalars merged onto its config record."""

from __future__ import annotations

from collections.abc import Mapping

import attrs

from minisim import units
from minisim.model.config import (
    Metrics,
    Model,
    NoiseWindow,
    Perception,
    Scenario,
    SensorNoise,
    Trace,
)
from minisim.scenario import convert as cv
from minisim.scenario.checker import BAD, Checker, found
from minisim.scenario.people import _overlaps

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
            raw = ck.table(table[sensor], key)
            fields = ck.fields({k: v for k, v in raw.items() if k != "by_time"}, key, SENSOR_FIELDS)
            noise = attrs.evolve(getattr(base, sensor), **fields)
            if "by_time" in raw:
                windows = _by_time(ck, raw["by_time"], f"{key}.by_time", noise)
                noise = attrs.evolve(noise, by_time=windows)
            changes[sensor] = noise
    return attrs.evolve(base, **changes)


def _by_time(ck: Checker, raw: object, key: str, noise: SensorNoise) -> tuple[NoiseWindow, ...]:
    """``by_time = [{ between = "20:00-07:00", miss_rate = 0.2 }, ...]``: windows of the day
    with their own values (any of the sensor's four), the sensor's values elsewhere (D-27)."""
    if not isinstance(raw, list | tuple) or not raw:
        ck.error(
            key,
            'expected a non-empty array of { between = "HH:MM-HH:MM", miss_rate = ... }, '
            f"found {found(raw)}",
        )
        return ()
    out: list[NoiseWindow] = []
    texts: list[str] = []
    for i, entry in enumerate(raw):
        where = f"{key}[{i}]"
        table = ck.table(entry, where)
        if "between" not in table:
            ck.error(where, 'expected { between = "HH:MM-HH:MM", ... }, missing between')
            continue
        span = ck.value(table["between"], f"{where}.between", units.parse_interval)
        rest = {k: v for k, v in table.items() if k != "between"}
        if not rest:
            ck.error(where, f"expected at least one of {', '.join(SENSOR_FIELDS)} to change")
        fields = ck.fields(rest, where, SENSOR_FIELDS)
        if span is BAD:
            continue
        clash = next(
            (j for j, w in enumerate(out) if _overlaps((w.start_ms, w.end_ms), span)), None
        )
        if clash is not None:
            ck.error(
                f"{where}.between",
                f'expected windows that do not overlap, found "{table["between"]}", which '
                f'overlaps by_time[{clash}] ("{texts[clash]}")',
            )
            continue
        values = attrs.evolve(noise, **fields)
        out.append(
            NoiseWindow(
                span[0],
                span[1],
                values.miss_rate,
                values.miss_ms,
                values.false_rate,
                values.false_ms,
            )
        )
        texts.append(str(table["between"]))
    return tuple(out)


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
