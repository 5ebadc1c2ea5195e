"""A run's per-hour series, the whole-run picture of ``minisim plot`` (pure functions).

The same functions bin a run's :class:`~minisim.results.Trajectory` (for the summary's
``hourly`` key) and the messages of its trace (:mod:`minisim.run_plot`), so the figure drawn
from either source shows the same numbers. Per hour ``[k h, (k+1) h)`` of the run:

- ``wellbeing``: mean, min and max of the wellbeing sampled at regular times in the hour
  (the summary's ``[metrics] sample`` samples; every minute of the trace's exact drives);
- ``behaviours``: per behaviour, the share of the hour spent running it (idle time, waiting for
  a motivation to pass the threshold, is the rest);
- ``failures``: the behaviours that failed at their start or lost what they needed (D-6) and
  ended in the hour;
- ``temperature``: per learner, the mean Boltzmann temperature of the real steps that ended in
  the hour (null for an hour without steps, or for a learner without a temperature).

The last hour of a run that does not end on the hour is shorter: its shares are of its length.
Numbers are rounded (wellbeing to 0.01, shares to 0.0001, temperatures to 4 significant
digits): they are for reading and drawing, not for further statistics.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

from minisim.events import FAILED, LOST
from minisim.metrics import binned_means, visit_temperatures
from minisim.results import Trajectory
from minisim.spaces import BEHAVIOURS

BIN_MS = 3_600_000
FAILED_OUTCOMES = (FAILED, LOST)


def n_bins(end_ms: int, bin_ms: int = BIN_MS) -> int:
    """How many bins cover ``[0, end_ms)`` (at least one)."""
    return max(1, math.ceil(end_ms / bin_ms))


def _round(x: float | None, digits: int) -> float | None:
    return None if x is None else round(x, digits)


def _significant(x: float | None) -> float | None:
    return None if x is None else float(f"{x:.4g}")


def wellbeing_bins(
    t_ms: Sequence[int], values: Sequence[float], end_ms: int, bin_ms: int = BIN_MS
) -> dict[str, list[float | None]]:
    """Mean, min and max of the samples in each bin (None for a bin without samples)."""
    n = n_bins(end_ms, bin_ms)
    bins: list[list[float]] = [[] for _ in range(n)]
    for t, v in zip(t_ms, values, strict=True):
        if 0 <= t < end_ms:
            bins[min(t // bin_ms, n - 1)].append(v)
    return {
        "mean": [_round(math.fsum(b) / len(b), 2) if b else None for b in bins],
        "min": [_round(min(b), 2) if b else None for b in bins],
        "max": [_round(max(b), 2) if b else None for b in bins],
    }


def time_shares(
    end_t_ms: Sequence[int],
    duration_ms: Sequence[int],
    labels: Sequence[int],
    n_labels: int,
    end_ms: int,
    bin_ms: int = BIN_MS,
) -> list[list[float]]:
    """Per label, per bin, the share of the bin covered by intervals ``[end - duration, end)``
    of that label (an interval spanning bins is split between them)."""
    n = n_bins(end_ms, bin_ms)
    covered = [[0.0] * n for _ in range(n_labels)]
    for end, d, label in zip(end_t_ms, duration_ms, labels, strict=True):
        start, end = max(0, end - d), min(end, end_ms)
        k = start // bin_ms
        while start < end and k < n:
            stop = min(end, (k + 1) * bin_ms)
            covered[label][k] += stop - start
            start, k = stop, k + 1
    lengths = [min(end_ms, (k + 1) * bin_ms) - k * bin_ms for k in range(n)]
    return [
        [
            round(c / length, 4) if length > 0 else 0.0
            for c, length in zip(row, lengths, strict=True)
        ]
        for row in covered
    ]


def counts(
    t_ms: Sequence[int], flags: Sequence[bool], end_ms: int, bin_ms: int = BIN_MS
) -> list[int]:
    """Per bin, how many flagged events it holds (an event at ``end_ms`` joins the last bin)."""
    n = n_bins(end_ms, bin_ms)
    out = [0] * n
    for t, flag in zip(t_ms, flags, strict=True):
        if flag:
            out[min(max(0, t) // bin_ms, n - 1)] += 1
    return out


def temperature_bins(
    t_ms: Sequence[int], values: Sequence[float | None], end_ms: int, bin_ms: int = BIN_MS
) -> list[float | None]:
    """Per bin, the mean of the steps' temperatures (None where there is none)."""
    return [_significant(v) for v in binned_means(t_ms, values, bin_ms, end_ms)]


def series(
    *,
    sample_t_ms: Sequence[int],
    sample_wellbeing: Sequence[float],
    step_end_ms: Sequence[int],
    step_duration_ms: Sequence[int],
    step_action: Sequence[int],
    step_outcome: Sequence[str],
    temperatures: Mapping[str, tuple[Sequence[int], Sequence[float | None]]],
    end_ms: int,
    bin_ms: int = BIN_MS,
) -> dict[str, Any]:
    """One robot's per-hour series (the module docstring) from plain columns: the regular
    wellbeing samples, the real steps (end time, duration, behaviour index, outcome) and, per
    learner, the (end time, temperature) of its steps."""
    shares = time_shares(
        step_end_ms, step_duration_ms, step_action, len(BEHAVIOURS), end_ms, bin_ms
    )
    failed = [o in FAILED_OUTCOMES for o in step_outcome]
    return {
        "bin_seconds": bin_ms / 1000,
        "wellbeing": wellbeing_bins(sample_t_ms, sample_wellbeing, end_ms, bin_ms),
        "behaviours": dict(zip(BEHAVIOURS, shares, strict=True)),
        "failures": counts(step_end_ms, failed, end_ms, bin_ms),
        "temperature": {
            lid: temperature_bins(t, v, end_ms, bin_ms) for lid, (t, v) in temperatures.items()
        },
    }


def trajectory_series(
    trajectory: Trajectory,
    temperature: Mapping[str, Callable[[int], float | None] | None],
    end_ms: int,
) -> dict[str, Any]:
    """The per-hour series of one robot's trajectory; ``temperature[lid]`` is that learner's
    schedule T(t_A(s)) (None for a learner without one, e.g. a fixed policy)."""
    tr = trajectory
    temps = {
        lid: (tr.t_ms, visit_temperatures(tr.state, fn) if fn else [None] * len(tr))
        for lid, fn in temperature.items()
    }
    return series(
        sample_t_ms=tr.sample_t_ms,
        sample_wellbeing=tr.sample_wellbeing,
        step_end_ms=tr.t_ms,
        step_duration_ms=tr.duration_ms,
        step_action=tr.action,
        step_outcome=tr.outcome,
        temperatures=temps,
        end_ms=end_ms,
    )
