"""Streaming figures of one robot's run: what the summary, the value and the figure series need,
kept in memory that does not grow with the run's length (issue 14, item 8).

Every figure is computed from the same values in the same order as the per-step columns of
:class:`~minisim.sim.results.Trajectory` would give it, so the numbers are bit for bit those of the
list-based functions of :mod:`minisim.measure.metrics` and :mod:`minisim.measure.value`:

- counts (actions, outcomes) and sums over a prefix or an open-ended suffix of the steps or
  samples (the first wellbeing window, everything after the warm-up) are running sums
  (:class:`~minisim.measure.accumulators.RunningSum` adds as the builtin ``sum`` does);
- the last wellbeing window ends where the run ends, known only then: a ring of the latest
  ``window / sample_every + 2`` samples holds every sample it can contain;
- D-14's series of Q(s, a*) are needed whole (a settling step and an MSE against the mean of the
  last 10 %): each is a :class:`~minisim.measure.accumulators.SpilledSeries`, a few thousand
  values in memory and the rest in an unnamed temporary file (:func:`tempfile.TemporaryFile`:
  nothing is left behind, even after a kill), read back in chunks.

``RunningSum`` and ``SpilledSeries`` live in :mod:`minisim.measure.accumulators` and are importable
from here too.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import attrs

from minisim.events import FAILED, LOST, SUCCESS
from minisim.measure.accumulators import NEUMAIER, RunningSum, SpilledSeries
from minisim.measure.hourly import FAILED_OUTCOMES, HourlySeries
from minisim.measure.hourly import series as hourly_series
from minisim.measure.metrics import visit_temperatures
from minisim.model.spaces import N_ACTIONS, N_STATES, PAPER_POLICY


@attrs.define
class Trajectory:
    """One robot's real steps, one entry per executed behaviour (column lists, cheap to append).

    Kept only on request (``keep_steps``: tests, the Gymnasium env), since it grows with the run;
    the summary reads the run's :class:`Tally` instead.

    ``t_ms`` is the step's end; ``q_after[learner]`` holds Q(state, action) after that learner's
    update of the step (the series convergence metrics need, D-14).
    """

    t_ms: list[int] = attrs.field(factory=list)
    state: list[int] = attrs.field(factory=list)
    action: list[int] = attrs.field(factory=list)
    outcome: list[str] = attrs.field(factory=list)
    reward: list[float] = attrs.field(factory=list)
    duration_ms: list[int] = attrs.field(factory=list)
    next_state: list[int] = attrs.field(factory=list)
    q_after: dict[str, list[float]] = attrs.field(factory=dict)
    sample_t_ms: list[int] = attrs.field(factory=list)
    sample_wellbeing: list[float] = attrs.field(factory=list)

    def __len__(self) -> int:
        return len(self.t_ms)


class FigureSeries:
    """What :mod:`minisim.runner.figure_series` needs per step (opt-in: ``Tally.collect_figures``):
    per-hour action counts and visit temperatures, and the wellbeing samples of the first
    ``head_ms``. Bins grow with the run's hours (kilobytes for a year), nothing per step."""

    def __init__(self, explorations: Mapping[str, object], bin_ms: int, head_ms: int) -> None:
        self.bin_ms, self.head_ms = bin_ms, head_ms
        self._explorations = dict(explorations)
        self._visits = [0] * N_STATES
        self._actions: list[list[int]] = []
        self._sums: dict[str, list[float]] = {lid: [] for lid in explorations}
        self._counts: dict[str, list[int]] = {lid: [] for lid in explorations}
        # A step ending exactly at the run's end joins the last bin, known only at the end:
        # the temperatures of the newest instant wait here (binned_means' order of additions).
        self._pending_t = -1
        self._pending: list[tuple[str, float]] = []
        self.head_t_ms: list[int] = []
        self.head_w: list[float] = []

    def step(self, t_ms: int, s: int, a: int) -> None:
        k = t_ms // self.bin_ms
        actions = self._actions
        while len(actions) <= k:
            actions.append([0] * N_ACTIONS)
        actions[k][a] += 1
        n = self._visits[s]
        self._visits[s] = n + 1
        if t_ms != self._pending_t:
            self._flush(None)
            self._pending_t = t_ms
        for lid, exploration in self._explorations.items():
            temperature = None if exploration is None else exploration.temperature(n)
            if temperature is not None:
                self._pending.append((lid, temperature))

    def _flush(self, n_bins: int | None) -> None:
        if not self._pending:
            return
        k = self._pending_t // self.bin_ms
        if n_bins is not None:
            k = min(k, n_bins - 1)
        for lid, v in self._pending:
            sums, counts = self._sums[lid], self._counts[lid]
            while len(sums) <= k:
                sums.append(0.0)
                counts.append(0)
            sums[k] += v
            counts[k] += 1
        self._pending = []

    def sample(self, t_ms: int, w: float) -> None:
        if t_ms < self.head_ms:
            self.head_t_ms.append(t_ms)
            self.head_w.append(w)

    def binned(self, end_ms: int) -> tuple[list[list[int]], dict[str, list[float | None]]]:
        """Per-bin action counts and mean temperatures up to ``end_ms``, as
        :func:`~minisim.measure.metrics.binned_counts` and
        :func:`~minisim.measure.metrics.binned_means` of the
        per-step columns would give them."""
        n_bins = max(1, -(-end_ms // self.bin_ms))
        actions = [list(row) for row in self._actions[:n_bins]]
        actions += [[0] * N_ACTIONS for _ in range(n_bins - len(actions))]
        for row in self._actions[n_bins:]:
            for a, c in enumerate(row):
                actions[-1][a] += c
        # Binning the newest instant into a copy leaves the collector as it was.
        sums = {lid: list(v) for lid, v in self._sums.items()}
        counts = {lid: list(v) for lid, v in self._counts.items()}
        k = min(self._pending_t // self.bin_ms, n_bins - 1) if self._pending else 0
        for lid, v in self._pending:
            while len(sums[lid]) <= k:
                sums[lid].append(0.0)
                counts[lid].append(0)
            sums[lid][k] += v
            counts[lid][k] += 1
        temperatures = {}
        for lid in sums:
            s = sums[lid][:n_bins] + [0.0] * (n_bins - len(sums[lid]))
            c = counts[lid][:n_bins] + [0] * (n_bins - len(counts[lid]))
            temperatures[lid] = [x / n if n else None for x, n in zip(s, c, strict=True)]
        return actions, temperatures


class Tally:
    """One robot's run as streaming figures (module docstring); fed by the robot's processes
    (:meth:`step`, :meth:`learner_sink`, :meth:`sample`) and read at any time.

    ``window_ms``: the summary's first/last wellbeing windows; ``warmup_ms``: where the value
    starts (:mod:`minisim.measure.value`); ``sample_ms``: the wellbeing sample period (sizes the
    ring of
    the last window). ``steps``: also keep every step's columns (tests, the Gymnasium env): that
    record grows with the run.
    """

    def __init__(
        self,
        learner_ids: Sequence[str],
        *,
        window_ms: int,
        warmup_ms: int,
        sample_ms: int,
        steps: Trajectory | None = None,
        reference: Sequence[int] = PAPER_POLICY,
    ) -> None:
        self.window_ms, self.warmup_ms = window_ms, warmup_ms
        self.steps = steps
        self.reference = tuple(reference)
        self.actions = 0
        self.outcomes = {SUCCESS: 0, FAILED: 0, LOST: 0}
        #: Per perceived state, the time spent in the behaviours chosen there.
        self.state_ms = [0] * N_STATES
        self._rewards = RunningSum()  # the steps ending at or after the warm-up
        self._failed_after_warmup = 0
        self._first = RunningSum()  # the samples of [0, window)
        self._kept = RunningSum()  # the samples at or after the warm-up but the newest
        self._newest: tuple[int, float] | None = None
        self._ring: deque[tuple[int, float]] = deque(maxlen=window_ms // sample_ms + 2)
        #: Per learner, per state s: Q(s, reference[s]) after each real execution of the pair.
        self.d14: dict[str, list[SpilledSeries]] = {
            lid: [SpilledSeries() for _ in range(N_STATES)] for lid in learner_ids
        }
        self.figures: FigureSeries | None = None
        #: The summary's per-hour series (``minisim plot``), when the run asks for them.
        self.hourly: HourlySeries | None = None

    # ------------------------------------------------------------------ feeding
    def step(
        self, t_ms: int, s: int, a: int, outcome: str, reward: float, duration_ms: int, s2: int
    ) -> None:
        """One executed behaviour, ending at ``t_ms``."""
        self.actions += 1
        self.outcomes[outcome] += 1
        self.state_ms[s] += duration_ms
        if t_ms >= self.warmup_ms:
            if NEUMAIER:
                self._rewards.add(reward)
            else:  # RunningSum.add, inlined
                rewards = self._rewards
                rewards.n += 1
                rewards._total += reward
            if outcome != SUCCESS:
                self._failed_after_warmup += 1
        if self.figures is not None:
            self.figures.step(t_ms, s, a)
        hourly = self.hourly
        if hourly is not None:
            # HourlySeries.step's common case inlined (a step inside the newest step's hour, no
            # temperatures to bin): one call fewer per step.
            if hourly._lo <= t_ms - duration_ms and t_ms < hourly._hi and not hourly._temperatures:
                row = hourly._row
                row[a] += duration_ms
                if outcome in FAILED_OUTCOMES:
                    row[N_ACTIONS] += 1
            else:
                hourly.step(t_ms, s, a, outcome, duration_ms)
        steps = self.steps
        if steps is not None:
            steps.t_ms.append(t_ms)
            steps.state.append(s)
            steps.action.append(a)
            steps.outcome.append(outcome)
            steps.reward.append(reward)
            steps.duration_ms.append(duration_ms)
            steps.next_state.append(s2)

    def learner_sink(self, lid: str) -> Callable[[int, int, float], None]:
        """``add(s, a, q_after)`` for learner ``lid``'s update of each step."""
        series = self.d14[lid]
        reference = self.reference
        if self.steps is None:

            def add(s: int, a: int, q: float) -> None:
                if a == reference[s]:
                    # series[s].append(q), inlined (one call fewer per step)
                    one = series[s]
                    buf = one._buf
                    buf.append(q)
                    if len(buf) >= one._spill_values:
                        one._spill()

            return add
        column = self.steps.q_after.setdefault(lid, [])

        def add_and_keep(s: int, a: int, q: float) -> None:
            column.append(q)
            if a == reference[s]:
                series[s].append(q)

        return add_and_keep

    def sample(self, t_ms: int, w: float) -> None:
        """One regular wellbeing sample (samples come in increasing time)."""
        if t_ms < self.window_ms:
            self._first.add(w)
        newest = self._newest
        # Only the newest sample can lie at the run's end (excluded from the value), so it
        # joins the value's sum once a later one exists.
        if newest is not None and newest[0] >= self.warmup_ms:
            if NEUMAIER:
                self._kept.add(newest[1])
            else:  # RunningSum.add, inlined
                kept = self._kept
                kept.n += 1
                kept._total += newest[1]
        self._newest = pair = (t_ms, w)
        self._ring.append(pair)
        if self.figures is not None:
            self.figures.sample(t_ms, w)
        if self.hourly is not None:
            self.hourly.sample(t_ms, w)
        if self.steps is not None:
            self.steps.sample_t_ms.append(t_ms)
            self.steps.sample_wellbeing.append(w)

    def collect_figures(
        self, explorations: Mapping[str, object], bin_ms: int, head_ms: int
    ) -> None:
        """Also collect :class:`FigureSeries` (before the run)."""
        self.figures = FigureSeries(explorations, bin_ms, head_ms)

    # ------------------------------------------------------------------ reading
    def window_means(self, end_ms: int) -> tuple[float | None, float | None]:
        """:func:`minisim.measure.metrics.window_means` of the samples for a run ending at
        ``end_ms``."""
        start_last = end_ms - self.window_ms
        last = RunningSum()
        for t, w in self._ring:
            if start_last <= t < end_ms:
                last.add(w)
        return self._first.mean(), last.mean()

    def value(self, warmup_ms: int, end_ms: int) -> dict[str, Any]:
        """:func:`minisim.measure.value.figures` of this run (``warmup_ms`` must be the tally's)."""
        if warmup_ms != self.warmup_ms:
            raise ValueError(f"the tally kept the value after {self.warmup_ms} ms, not {warmup_ms}")
        kept = self._kept.copy()
        newest = self._newest
        if newest is not None and warmup_ms <= newest[0] < end_ms:
            kept.add(newest[1])
        rewards = self._rewards
        hours = max(0, end_ms - warmup_ms) / 3_600_000
        return {
            "wellbeing": kept.mean(),
            "reward_per_step": rewards.mean(),
            "reward_per_hour": rewards.value / hours if hours > 0 else None,
            "failure_share": self._failed_after_warmup / rewards.n if rewards.n else None,
            "steps": rewards.n,
            "samples": kept.n,
        }

    def close(self) -> None:
        """Drop the series' temporary files (the D-14 figures read as empty afterwards)."""
        for series in self.d14.values():
            for s in series:
                s.close()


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
    return hourly_series(
        sample_t_ms=tr.sample_t_ms,
        sample_wellbeing=tr.sample_wellbeing,
        step_end_ms=tr.t_ms,
        step_duration_ms=tr.duration_ms,
        step_action=tr.action,
        step_outcome=tr.outcome,
        temperatures=temps,
        end_ms=end_ms,
    )
