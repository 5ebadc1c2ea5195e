"""The overview level of a trace: one robot's life per simulated minute and per hour.

A whole run is too long to read from the lossless topics (over a day the drive plots are a solid
band), so every trace also carries, per period, the mean, min and max of each drive and of the
wellbeing, the share of time in each behaviour, the failures and losses, the Eq. 9 reward, who
was with the robot, the perception errors, and the acting learner's mean temperature and reward.

Exact, not sampled: the drives' path is the piecewise-linear one the lossless ``/drives`` topic
gives (its points, and the path's value at the end of the last closed segment), so a period's
mean is the integral of that path over the period divided by its length (trapezoids between
breakpoints, the path interpolated at the period's edges), and min/max are taken over the
breakpoints and edges. Behaviours, presence and perception are step functions of time, credited
to each period by overlap.

Records are collected in plain lists (cheap on the hot path), the drive path's points as numpy
blocks from the batched writer, and each simulated hour is reduced at once with numpy when the
drive path is known past its end; a minute is a sum over its pieces, an hour the same over its
60 minutes. The messages are msgspec Structs built a column at a time (:mod:`.messages`),
stamped at the end of the period they cover (the last, partial period at the run's end).
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Any

import numpy as np

from minisim.model.drives import FIXED
from minisim.model.spaces import BEHAVIOURS
from minisim.trace import messages as msg

#: The two periods (ms): fixed, documented in traces/README.md.
MINUTE, HOUR = 60_000, 3_600_000
IDLE = len(BEHAVIOURS)  # the behaviour "state" when none runs (before the first one)
#: Perception error states of a sensor.
CORRECT, MISS, FALSE = 0, 1, 2
_OUTCOMES = {"success": 0, "failed": 1, "lost": 2}


class _Steps:
    """A step function of time with integer states: its changes, credited to periods later."""

    __slots__ = ("times", "states", "state")

    def __init__(self, state: int) -> None:
        self.times: list[int] = []
        self.states: list[int] = []
        self.state = state  # the state at the start of the pending hour

    def set(self, t: int, state: int) -> None:
        self.times.append(t)
        self.states.append(state)

    def split(self, h1: int) -> tuple[list[int], list[int], int]:
        """The changes before ``h1`` (removed) and the state they start from."""
        k = bisect_left(self.times, h1)
        times, states, state0 = self.times[:k], self.states[:k], self.state
        if k:
            self.state = states[-1]
            del self.times[:k], self.states[:k]
        return times, states, state0


def _step_durations(
    functions: list[tuple[list[int], list[int], int, int]], edges: np.ndarray
) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per period (between consecutive ``edges``) of each step function ``(change times, new
    states, state at the first edge, number of states)``: ms spent in each state, and the
    number of changes into each state. All functions are reduced together (one set of numpy
    calls an hour, not one per function): function ``k``'s states are numbered after those of
    the functions before it."""
    bins = len(edges) - 1
    h0 = int(edges[0])
    inner = edges[1:].tolist()
    t: list[int] = []
    s: list[int] = []  # a change's state; an edge keeps the one before (-1)
    sizes, offsets, n_changes = [], [], []
    change_t: list[int] = []
    change_new: list[int] = []
    change_prev: list[int] = []
    total = 0
    for times, states, state0, n in functions:
        t.append(h0)
        t += times
        t += inner
        s.append(state0)
        s += states
        s += [-1] * bins
        sizes.append(1 + len(times) + bins)
        offsets.append(total)
        n_changes.append(len(times))
        change_t += times
        change_new += states
        if states:
            change_prev.append(state0)
            change_prev += states[:-1]
        total += n
    k = len(functions)
    offset = np.repeat(offsets, sizes)
    function = np.repeat(np.arange(k), sizes)
    t_a = np.array(t, dtype=np.int64)
    s_a = np.array(s, dtype=np.int64)
    s_a = np.where(s_a >= 0, s_a + offset, -1)
    # Sorted by function, then time (stable: at one instant, the changes before the edge).
    order = np.argsort(function * (int(edges[-1]) - h0 + 1) + (t_a - h0), kind="stable")
    t_a, s_a, function = t_a[order], s_a[order], function[order]
    filled = np.maximum.accumulate(np.where(s_a >= 0, np.arange(len(s_a)), 0))
    s_a = s_a[filled]
    same = function[1:] == function[:-1]  # a piece, not the step from one function to the next
    period = np.searchsorted(edges, t_a[:-1][same], side="right") - 1
    durations = np.bincount(
        period * total + s_a[:-1][same], weights=np.diff(t_a)[same], minlength=bins * total
    ).reshape(bins, total)
    entered = np.zeros((bins, total))
    if change_t:
        change_offset = np.repeat(offsets, n_changes)
        new = np.array(change_new, dtype=np.int64) + change_offset
        moved = new != np.array(change_prev, dtype=np.int64) + change_offset
        p = np.searchsorted(edges, np.array(change_t, dtype=np.int64)[moved], side="right") - 1
        entered = np.bincount(p * total + new[moved], minlength=bins * total)
        entered = entered.reshape(bins, total).astype(float)
    return [
        (durations[:, o : o + n], entered[:, o : o + n])
        for o, (_, _, _, n) in zip(offsets, functions, strict=True)
    ]


def _path_stats(
    t: np.ndarray, v: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, min and max per period of the piecewise-linear path through points ``(t, v)``
    (rows sorted by time, covering the edges), one column per variable."""
    at_edges = np.column_stack([np.interp(edges, t, v[:, j]) for j in range(v.shape[1])])
    # A point on an edge is the edge's own value: kept once. (The edges are sorted: a lookup
    # of each point, a quarter of np.isin's time.)
    nearest = edges[np.minimum(np.searchsorted(edges, t), len(edges) - 1)]
    inside = (t > edges[0]) & (t < edges[-1]) & (nearest != t)
    tt = np.concatenate((t[inside], edges))
    vv = np.concatenate((v[inside], at_edges))
    order = np.argsort(tt, kind="stable")
    tt, vv = tt[order], vv[order]
    starts = np.searchsorted(tt, edges)
    areas = np.diff(tt)[:, None] * (vv[:-1] + vv[1:]) / 2
    integral = np.add.reduceat(areas, starts[:-1], axis=0)
    lengths = np.diff(edges)[:, None]
    low = np.minimum(np.minimum.reduceat(vv, starts[:-1], axis=0), at_edges[1:])
    high = np.maximum(np.maximum.reduceat(vv, starts[:-1], axis=0), at_edges[1:])
    # Clipped: rounding must not put a mean (of a constant path, say) outside its own range.
    return np.clip(integral / lengths, low, high), low, high


class Overview:
    """One robot's overview: feed it the robot's records in time order, and the drive path's
    points as the lossless writer logs them; :meth:`complete` returns the finished periods'
    messages as ``(t_ms, "minute" | "hour", robot message, learner message or None)``, each
    message its JSON."""

    def __init__(self, people: list[str], ideals: list[int], learner: str | None) -> None:
        self.people = people
        self._ideals = ideals
        self.learner = learner
        self.hour_start = 0  # the pending hour [hour_start, hour_start + HOUR)
        # The drive path's points (t, 4 drives, wellbeing) in time order: blocks of rows, then
        # single points.
        self._blocks: list[np.ndarray] = []
        self._points: list[tuple[float, ...]] = []
        self._known_fp: tuple[int, tuple[int, ...]] | None = None  # where knowledge ends
        self.behaviour = _Steps(IDLE)
        self.someone = _Steps(0)  # number of people with the robot
        self.person = {p: _Steps(0) for p in people}
        self._people_struct = msg.people_struct(people)
        self._truth = [False, False]  # user, music
        self._perceived = [False, False]
        self.errors = [_Steps(CORRECT), _Steps(CORRECT)]
        self._ends: list[tuple[int, int, float]] = []  # (t, outcome, reward)
        self._steps: list[tuple[int, float, float]] = []  # (t, temperature, reward)

    # ------------------------------------------------------------------ feeding
    def point(self, t_ms: int, x: list[int], wellbeing: float) -> None:
        self._points.append(
            (t_ms, x[0] / FIXED, x[1] / FIXED, x[2] / FIXED, x[3] / FIXED, wellbeing)
        )

    def add_points(self, block: np.ndarray) -> None:
        """Points as rows ``(t, 4 drives, wellbeing)``, later than every point so far (the
        batched writer: no Python call per point)."""
        if self._points:
            self._blocks.append(np.array(self._points, dtype=float))
            self._points = []
        self._blocks.append(block)

    def points(self) -> np.ndarray:
        """The path's points fed and still kept, as rows ``(t, 4 drives, wellbeing)``."""
        rows = [*self._blocks, np.array(self._points, dtype=float).reshape(-1, 6)]
        return np.concatenate(rows)

    def known_until(self, t_ms: int, x: tuple[int, ...]) -> None:
        """The drive path is known up to ``t_ms``, where the drives are ``x`` (fixed point)."""
        self._known_fp = (t_ms, x)  # turned into a point only if an hour ends after the last

    def _known(self) -> tuple[float, ...] | None:
        if self._known_fp is None:
            return None
        t_ms, x = self._known_fp
        deficits = sum(abs(x[i] - self._ideals[i]) for i in range(4))
        # As the writer's points: the float nearest the exact wellbeing.
        return (t_ms, *(x[i] / FIXED for i in range(4)), (400 * FIXED - deficits) / (4 * FIXED))

    def presence(self, t: int, person: str, present: bool, count: int) -> None:
        self.someone.set(t, count)
        steps = self.person.get(person)
        if steps is not None:
            steps.set(t, int(present))
        self._truth[0] = count > 0
        self._error(t, 0)

    def music(self, t: int, on: bool) -> None:
        self._truth[1] = on
        self._error(t, 1)

    def perceived(self, t: int, sensor: int, perceived: bool) -> None:
        self._perceived[sensor] = perceived
        self._error(t, sensor)

    def _error(self, t: int, k: int) -> None:
        truth, perceived = self._truth[k], self._perceived[k]
        self.errors[k].set(t, CORRECT if truth == perceived else MISS if truth else FALSE)

    def ended(self, t: int, outcome: str, reward: float) -> None:
        self._ends.append((t, _OUTCOMES[outcome], reward))

    def step(self, t: int, temperature: float, reward: float) -> None:
        self._steps.append((t, temperature, reward))

    # ------------------------------------------------------------------ reducing
    def complete(self, known_ms: int) -> list[tuple[int, str, bytes, bytes | None]]:
        """Messages of every hour that ends at or before ``known_ms`` (the drive path is
        known that far and every record before it has been fed)."""
        out = []
        while self.hour_start + HOUR <= known_ms:
            out += self._reduce(self.hour_start + HOUR)
        return out

    def finish(self, end_ms: int) -> list[tuple[int, str, bytes, bytes | None]]:
        """Messages of the periods left at the run's end (the last ones partial)."""
        out = self.complete(end_ms)
        if end_ms > self.hour_start:
            out += self._reduce(end_ms)
        return out

    def _path_points(self, h1: int) -> np.ndarray:
        """The points that give the path over the pending hour ending at ``h1``; the last one
        before ``h1`` (or the one at it) is kept for the next hour."""
        blocks = self._blocks
        if self._points:
            blocks.append(np.array(self._points, dtype=float))
            self._points = []
        points = blocks[0] if len(blocks) == 1 else np.concatenate(blocks or [np.empty((0, 6))])
        last = points[-1, 0] if len(points) else None
        if last is None or last < h1:
            known = self._known()
            if known is not None and (last is None or known[0] > last):
                points = np.vstack((points, known))
            if points[-1, 0] < h1:  # the path holds its last value (the run ends between ticks)
                points = np.vstack((points, (h1, *points[-1, 1:])))
        times = points[:, 0]
        k = int(np.searchsorted(times, h1, side="left"))
        keep = max(k - 1, 0)  # the last point before h1 stays, to interpolate the next hour
        if k < len(points) and times[k] == h1:
            keep = k
        self._blocks = [points[keep:]]
        return points[: min(k + 1, len(points))]

    def _reduce(self, h1: int) -> list[tuple[int, str, bytes, bytes | None]]:
        h0 = self.hour_start
        edges = np.arange(h0, h1, MINUTE, dtype=np.int64)
        edges = np.append(edges, h1)
        bins = len(edges) - 1
        path = self._path_points(h1)
        mean, low, high = _path_stats(path[:, 0], path[:, 1:], edges.astype(float))

        behaviour = (*self.behaviour.split(h1), IDLE + 1)
        s_t, s_s, s_0 = self.someone.split(h1)
        someone = (s_t, s_s, s_0, max([len(self.people), *s_s, s_0]) + 1)
        people = [(*steps.split(h1), 2) for steps in self.person.values()]
        errors = [(*e.split(h1), 3) for e in self.errors]
        reduced = _step_durations([behaviour, someone, *people, *errors], edges)
        shares, counts = reduced[0][0], reduced[1][0]
        people = [d[:, 1] for d, _ in reduced[2 : 2 + len(people)]]
        errors = reduced[2 + len(people) :]

        ends = [e for e in self._ends if e[0] < h1]
        del self._ends[: len(ends)]
        e = np.array(ends, dtype=float).reshape(-1, 3)
        period = np.searchsorted(edges, e[:, 0], side="right") - 1
        outcome = e[:, 1].astype(np.int64)
        n_end = np.bincount(period, minlength=bins)
        fails = np.bincount(period[outcome == 1], minlength=bins)
        losses = np.bincount(period[outcome == 2], minlength=bins)
        reward = np.bincount(period, weights=e[:, 2], minlength=bins)

        steps = [s for s in self._steps if s[0] < h1]
        del self._steps[: len(steps)]
        st = np.array(steps, dtype=float).reshape(-1, 3)
        sp = np.searchsorted(edges, st[:, 0], side="right") - 1
        n_steps = np.bincount(sp, minlength=bins)
        temperature = np.bincount(sp, weights=st[:, 1], minlength=bins)
        step_reward = np.bincount(sp, weights=st[:, 2], minlength=bins)

        lengths = np.diff(edges).astype(float)
        minute = _Columns(
            lengths, mean, low, high, shares, counts, people, errors,
            n_end, fails, losses, reward, n_steps, temperature, step_reward,
        )  # fmt: skip
        robot_m, learner_m = minute.messages(self._people_struct, self.learner)
        robot_h, learner_h = minute.total().messages(self._people_struct, self.learner)
        # A period without updates has no learner message: it has no mean temperature or
        # reward, and a 0 there would draw a false drop in a plot.
        updated = (n_steps > 0).tolist()
        if learner_m is None:
            learner_m = [None] * bins
        else:
            learner_m = [m if u else None for m, u in zip(learner_m, updated, strict=True)]
        learner_h = learner_h[0] if learner_h and any(updated) else None
        ends_at = edges[1:].tolist()
        out: list[tuple[int, str, bytes, bytes | None]] = list(
            zip(ends_at, ["minute"] * bins, robot_m, learner_m, strict=True)
        )
        out.append((h1, "hour", robot_h[0], learner_h))
        self.hour_start = h1
        return out


class _Columns:
    """The per-period sums of :meth:`Overview._reduce`, turned into messages."""

    def __init__(self, *columns: Any) -> None:
        (lengths, mean, low, high, shares, counts, people, errors) = columns[:8]
        (n_end, fails, losses, reward, n_steps, temperature, step_reward) = columns[8:]
        self.lengths, self.mean, self.low, self.high = lengths, mean, low, high
        self.shares, self.counts, self.people, self.errors = shares, counts, people, errors
        self.n_end, self.fails, self.losses, self.reward = n_end, fails, losses, reward
        self.n_steps, self.temperature, self.step_reward = n_steps, temperature, step_reward

    def total(self) -> _Columns:
        """The same sums over the whole hour (one period)."""
        w = self.lengths[:, None]

        def s(a: np.ndarray) -> np.ndarray:
            return a.sum(axis=0, keepdims=True)

        return _Columns(
            s(self.lengths), s(self.mean * w) / self.lengths.sum(),
            self.low.min(axis=0, keepdims=True), self.high.max(axis=0, keepdims=True),
            s(self.shares), s(self.counts), [s(v) for v in self.people],
            [(s(a), s(b)) for a, b in self.errors], s(self.n_end), s(self.fails),
            s(self.losses), s(self.reward), s(self.n_steps), s(self.temperature),
            s(self.step_reward),
        )  # fmt: skip

    def messages(
        self, people_struct: type, learner: str | None
    ) -> tuple[list[bytes], list[bytes] | None]:
        """Each period's robot message and, with a ``learner``, its learner message, as JSON.
        Built a column at a time (msgspec Structs, :mod:`.messages`): per period, only the
        Structs' constructors run in Python."""
        lengths = self.lengths
        n = len(lengths)
        seconds = (lengths / 1000).tolist()
        per_period = lengths[:, None]
        counts = self.counts / per_period
        with_robot = map(
            msg.WithRobot,
            (1.0 - counts[:, 0]).tolist(),
            # Not a matrix product: numpy's BLAS threads would wake (and spin) for it. (With
            # three or more people the last bit may differ from the product's rounding.)
            (counts * np.arange(counts.shape[1], dtype=float)).sum(axis=1).tolist(),
        )
        people = (
            map(people_struct, *((v / lengths).tolist() for v in self.people))
            if self.people
            else [people_struct()] * n
        )
        (user_d, user_c), (music_d, music_c) = self.errors
        user_d, music_d = user_d / per_period, music_d / per_period
        perception = map(
            msg.PerceptionErrors,
            user_d[:, MISS].tolist(),
            user_d[:, FALSE].tolist(),
            music_d[:, MISS].tolist(),
            music_d[:, FALSE].tolist(),
            (user_c[:, MISS] + music_c[:, MISS]).astype(np.int64).tolist(),
            (user_c[:, FALSE] + music_c[:, FALSE]).astype(np.int64).tolist(),
        )
        stats = [
            map(msg.Stats, m, lo, hi)
            for m, lo, hi in zip(
                self.mean.T.tolist(), self.low.T.tolist(), self.high.T.tolist(), strict=True
            )
        ]
        robot = msg.json_lines(
            list(
                map(
                    msg.OverviewPeriod,
                    seconds,
                    *stats,
                    map(msg.Shares, *(self.shares / per_period).T.tolist()),
                    self.n_end.tolist(),
                    self.fails.tolist(),
                    self.losses.tolist(),
                    np.divide(self.reward, np.maximum(self.n_end, 1)).tolist(),
                    with_robot,
                    people,
                    perception,
                )
            )
        )
        if learner is None:
            return robot, None
        div = np.maximum(self.n_steps, 1)
        learners = msg.json_lines(
            list(
                map(
                    msg.LearnerPeriod,
                    [learner] * n,
                    seconds,
                    self.n_steps.tolist(),
                    (self.temperature / div).tolist(),
                    (self.step_reward / div).tolist(),
                )
            )
        )
        return robot, learners
