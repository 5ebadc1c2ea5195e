"""A run's per-hour series, the whole-run picture of ``minisim plot`` (pure functions).

The same functions bin a run's :class:`~minisim.sim.results.Trajectory` (for the summary's
``hourly`` key) and the messages of its trace (:mod:`minisim.report.run_picture`), so the
figure drawn from either source shows the same numbers. Per hour ``[k h, (k+1) h)`` of the run:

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
from minisim.measure.metrics import binned_means
from minisim.model.spaces import BEHAVIOURS, N_ACTIONS, N_STATES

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


class HourlySeries:
    """:func:`series` built as the run goes, for the summary's ``hourly`` key without keeping the
    run's steps (memory grows with its hours, not its steps: kilobytes for a year).

    Fed by the robot's tally (:meth:`step` for each real step, :meth:`sample` for each regular
    wellbeing sample, both in time order); :meth:`series` gives, at any time, exactly what
    :func:`series` of the run's columns gives: each figure adds the same values in the same order
    (covered time and counts are whole milliseconds and integers; a bin's samples are summed
    with :func:`math.fsum` when the bin is complete; temperatures wait in their bin until it is
    complete, so that a step ending exactly at the run's end can still join the last bin as
    :func:`~minisim.measure.metrics.binned_means` has it).
    """

    def __init__(self, schedules: Mapping[str, Callable[[int], float | None] | None]) -> None:
        self.bin_ms = BIN_MS
        self._schedules = dict(schedules)
        # Only the learners with a temperature cost anything per step (a fixed policy has none).
        self._temperatures = [(lid, f) for lid, f in self._schedules.items() if f is not None]
        self._visits = [0] * N_STATES
        # Per bin: the time covered by each behaviour, then the failures ending in the bin.
        self._bins: list[list[int]] = [[0] * (N_ACTIONS + 1)]
        # The bin the newest step ended in, and its span: a step inside it (most of them) adds
        # to that row and nothing else.
        self._row = self._bins[0]
        self._lo, self._hi = 0, BIN_MS
        self._well: list[tuple[float, float, float] | None] = []  # complete bins: mean, min, max
        self._bin_samples: list[float] = []
        self._bin = 0  # the bin the samples in _bin_samples belong to
        self._next_bin_ms = BIN_MS  # where that bin ends
        self._last_t = -1  # the newest sample's time: the only one that can lie at the end
        self._temp_sums: dict[str, list[float]] = {lid: [] for lid in schedules}
        self._temp_counts: dict[str, list[int]] = {lid: [] for lid in schedules}
        self._pending_bin = -1  # the bin of the temperatures not yet added
        self._pending: list[tuple[str, float]] = []

    @staticmethod
    def _grow(xs: list, k: int, zero: object) -> None:
        while len(xs) <= k:
            xs.append(zero)

    def step(self, end_ms: int, s: int, a: int, outcome: str, duration_ms: int) -> None:
        # Tally.step inlines the first branch when there are no temperatures: keep them alike.
        if self._lo <= end_ms - duration_ms and end_ms < self._hi:
            row = self._row
            row[a] += duration_ms
            if outcome in FAILED_OUTCOMES:
                row[N_ACTIONS] += 1
        else:
            self._step_across(end_ms, a, outcome, duration_ms)
        if self._temperatures:
            self._temperature(end_ms, s)

    def _step_across(self, end_ms: int, a: int, outcome: str, duration_ms: int) -> None:
        # A step outside the newest step's bin: split its time between the bins it covers.
        bin_ms, bins = self.bin_ms, self._bins
        start = max(0, end_ms - duration_ms)
        k = start // bin_ms
        while start < end_ms:
            stop = min(end_ms, (k + 1) * bin_ms)
            while len(bins) <= k:
                bins.append([0] * (N_ACTIONS + 1))
            bins[k][a] += stop - start
            start, k = stop, k + 1
        k = max(0, end_ms) // bin_ms
        while len(bins) <= k:
            bins.append([0] * (N_ACTIONS + 1))
        self._row = bins[k]
        self._lo, self._hi = k * bin_ms, (k + 1) * bin_ms
        if outcome in FAILED_OUTCOMES:
            self._row[N_ACTIONS] += 1

    def _temperature(self, end_ms: int, s: int) -> None:
        n = self._visits[s]
        self._visits[s] = n + 1
        k = end_ms // self.bin_ms
        if k != self._pending_bin:
            self._fold(self._temp_sums, self._temp_counts, self._pending, self._pending_bin)
            self._pending = []
            self._pending_bin = k
        for lid, schedule in self._temperatures:
            t = schedule(n)
            if t is not None:
                self._pending.append((lid, t))

    def _fold(self, sums, counts, pending, k: int) -> None:
        for lid, v in pending:
            self._grow(sums[lid], k, 0.0)
            self._grow(counts[lid], k, 0)
            sums[lid][k] += v
            counts[lid][k] += 1

    def sample(self, t_ms: int, w: float) -> None:
        if t_ms >= self._next_bin_ms:
            self._close_bin(t_ms // self.bin_ms)
        self._bin_samples.append(w)
        self._last_t = t_ms

    def _close_bin(self, k: int) -> None:
        # The samples' bin is complete: summarize it and start bin k.
        self._grow(self._well, self._bin, None)
        b = self._bin_samples
        self._well[self._bin] = (math.fsum(b) / len(b), min(b), max(b)) if b else None
        self._bin_samples = []
        self._grow(self._well, k - 1, None)
        self._bin = k
        self._next_bin_ms = (k + 1) * self.bin_ms

    def series(self, end_ms: int) -> dict[str, Any]:
        """:func:`series` of everything fed so far, for a run ending at ``end_ms``."""
        bin_ms = self.bin_ms
        n = n_bins(end_ms, bin_ms)
        well = list(self._well)
        b = self._bin_samples
        if self._last_t >= end_ms and b:
            b = b[:-1]  # a sample at the run's end is not in [0, end)
        self._grow(well, self._bin, None)
        well[self._bin] = (math.fsum(b) / len(b), min(b), max(b)) if b else well[self._bin]
        well = (well + [None] * n)[:n]
        lengths = [min(end_ms, (k + 1) * bin_ms) - k * bin_ms for k in range(n)]
        bins = self._bins + [[0] * (N_ACTIONS + 1) for _ in range(n - len(self._bins))]
        shares = {}
        for a, name in enumerate(BEHAVIOURS):
            shares[name] = [
                round(row[a] / length, 4) if length > 0 else 0.0
                for row, length in zip(bins[:n], lengths, strict=True)
            ]
        failures = [row[N_ACTIONS] for row in bins]
        failures[n - 1] += sum(failures[n:])
        failures = failures[:n]
        sums = {lid: list(v) for lid, v in self._temp_sums.items()}
        counts = {lid: list(v) for lid, v in self._temp_counts.items()}
        if self._pending:
            self._fold(sums, counts, self._pending, min(self._pending_bin, n - 1))
        temperature = {}
        for lid in sums:
            s = sums[lid][:n] + [0.0] * (n - len(sums[lid]))
            c = counts[lid][:n] + [0] * (n - len(counts[lid]))
            temperature[lid] = [
                _significant(x / m) if m else None for x, m in zip(s, c, strict=True)
            ]
        return {
            "bin_seconds": bin_ms / 1000,
            "wellbeing": {
                "mean": [None if w is None else _round(w[0], 2) for w in well],
                "min": [None if w is None else _round(w[1], 2) for w in well],
                "max": [None if w is None else _round(w[2], 2) for w in well],
            },
            "behaviours": shares,
            "failures": failures,
            "temperature": temperature,
        }
