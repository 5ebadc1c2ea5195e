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

Records are collected in plain lists (cheap on the hot path) and each simulated hour is reduced
at once with numpy when the drive path is known past its end; a minute is a sum over its
pieces, an hour the same over its 60 minutes. Messages are stamped at the end of the period
they cover (the last, partial period at the run's end).
"""

from __future__ import annotations

from bisect import bisect_left
from typing import Any

import numpy as np

from minisim.drives import FIXED
from minisim.spaces import BEHAVIOURS, DRIVES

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
    times: list[int], states: list[int], state0: int, edges: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per period (between consecutive ``edges``): ms spent in each of ``n`` states, and the
    number of changes into each state."""
    bins = len(edges) - 1
    t = np.concatenate((edges[:1], np.asarray(times, dtype=np.int64), edges[1:]))
    order = np.argsort(t, kind="stable")
    t = t[order]
    # The state from each time on: a change sets it, an edge keeps the one before.
    s = np.concatenate(([state0], np.asarray(states, dtype=np.int64), np.full(bins, -1)))[order]
    keep = s >= 0
    filled = np.maximum.accumulate(np.where(keep, np.arange(len(s)), 0))
    s = s[filled]
    dt = np.diff(t)
    period = np.searchsorted(edges, t[:-1], side="right") - 1
    durations = np.bincount(period * n + s[:-1], weights=dt, minlength=bins * n)
    change_t = np.asarray(times, dtype=np.int64)
    entered = np.zeros(bins * n)
    if len(change_t):
        prev = np.concatenate(([state0], np.asarray(states[:-1], dtype=np.int64)))
        new = np.asarray(states, dtype=np.int64)
        moved = new != prev
        p = np.searchsorted(edges, change_t[moved], side="right") - 1
        entered = np.bincount(p * n + new[moved], minlength=bins * n).astype(float)
    return durations.reshape(bins, n), entered.reshape(bins, n)


def _path_stats(
    t: np.ndarray, v: np.ndarray, edges: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean, min and max per period of the piecewise-linear path through points ``(t, v)``
    (rows sorted by time, covering the edges), one column per variable."""
    at_edges = np.column_stack([np.interp(edges, t, v[:, j]) for j in range(v.shape[1])])
    inside = (t > edges[0]) & (t < edges[-1]) & ~np.isin(t, edges)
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
    messages as ``(t_ms, "minute" | "hour", robot message, learner message or None)``."""

    def __init__(self, people: list[str], ideals: list[int], learner: str | None) -> None:
        self.people = people
        self._ideals = ideals
        self.learner = learner
        self.hour_start = 0  # the pending hour [hour_start, hour_start + HOUR)
        self._points: list[tuple[float, ...]] = []  # (t, 4 drives, wellbeing)
        self._known_fp: tuple[int, tuple[int, ...]] | None = None  # where knowledge ends
        self.behaviour = _Steps(IDLE)
        self.someone = _Steps(0)  # number of people with the robot
        self.person = {p: _Steps(0) for p in people}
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

    def add_point(
        self, t_ms: int, tiredness: float, boredom: float, social: float, knowledge: float, w: float
    ) -> None:
        """:meth:`point` with the drives already divided by ``FIXED`` (the batched writer)."""
        self._points.append((t_ms, tiredness, boredom, social, knowledge, w))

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
    def complete(self, known_ms: int) -> list[tuple[int, str, dict, dict | None]]:
        """Messages of every hour that ends at or before ``known_ms`` (the drive path is
        known that far and every record before it has been fed)."""
        out = []
        while self.hour_start + HOUR <= known_ms:
            out += self._reduce(self.hour_start + HOUR, full=True)
        return out

    def finish(self, end_ms: int) -> list[tuple[int, str, dict, dict | None]]:
        """Messages of the periods left at the run's end (the last ones partial)."""
        out = self.complete(end_ms)
        if end_ms > self.hour_start:
            out += self._reduce(end_ms, full=False)
        return out

    def _path_points(self, h1: int) -> np.ndarray:
        points = self._points
        known = self._known() if not points or points[-1][0] < h1 else None
        if (not points or points[-1][0] < h1) and (
            known is not None and (not points or known[0] > points[-1][0])
        ):
            points.append(known)
        if points[-1][0] < h1:  # the path holds its last value (the run ends between ticks)
            points.append((h1, *points[-1][1:]))
        k = bisect_left(points, (h1,))
        keep = max(k - 1, 0)  # the last point before h1 stays, to interpolate the next hour
        if k < len(points) and points[k][0] == h1:
            keep = k
        used = np.array(points[: min(k + 1, len(points))], dtype=float)
        del points[:keep]
        return used

    def _reduce(self, h1: int, full: bool) -> list[tuple[int, str, dict, dict | None]]:
        h0 = self.hour_start
        edges = np.arange(h0, h1, MINUTE, dtype=np.int64)
        edges = np.append(edges, h1)
        bins = len(edges) - 1
        path = self._path_points(h1)
        mean, low, high = _path_stats(path[:, 0], path[:, 1:], edges.astype(float))

        b_t, b_s, b_0 = self.behaviour.split(h1)
        shares, _ = _step_durations(b_t, b_s, b_0, edges, IDLE + 1)
        s_t, s_s, s_0 = self.someone.split(h1)
        n_people = max([len(self.people), *s_s, s_0]) + 1
        counts, _ = _step_durations(s_t, s_s, s_0, edges, n_people)
        people = {}
        for name, steps in self.person.items():
            people[name] = _step_durations(*steps.split(h1), edges, 2)[0][:, 1]
        errors = [_step_durations(*e.split(h1), edges, 3) for e in self.errors]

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
        out: list[tuple[int, str, dict, dict | None]] = []
        minute = _Columns(
            lengths, mean, low, high, shares, counts, people, errors,
            n_end, fails, losses, reward, n_steps, temperature, step_reward,
        )  # fmt: skip
        hour = minute.total()
        robot_m, learner_m = minute.messages(self.learner is not None)
        robot_h, learner_h = hour.messages(self.learner is not None)
        for i in range(bins):
            out.append(
                (int(edges[i + 1]), "minute", robot_m[i], learner_m[i] if learner_m else None)
            )
        out.append((h1, "hour", robot_h[0], learner_h[0] if learner_h else None))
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
            s(self.shares), s(self.counts), {k: s(v) for k, v in self.people.items()},
            [(s(a), s(b)) for a, b in self.errors], s(self.n_end), s(self.fails),
            s(self.losses), s(self.reward), s(self.n_steps), s(self.temperature),
            s(self.step_reward),
        )  # fmt: skip

    def messages(self, learner: bool) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
        lengths = self.lengths
        n = len(lengths)
        share = self.shares / lengths[:, None]
        counts = self.counts / lengths[:, None]
        someone = 1.0 - counts[:, 0]
        mean_count = counts @ np.arange(counts.shape[1], dtype=float)
        people = {k: (v / lengths).tolist() for k, v in self.people.items()}
        err = [(d / lengths[:, None], c) for d, c in self.errors]
        n_end = self.n_end.tolist()
        reward = np.divide(self.reward, np.maximum(self.n_end, 1)).tolist()
        mean, low, high = self.mean.tolist(), self.low.tolist(), self.high.tolist()
        share_l, someone_l, count_l = share.tolist(), someone.tolist(), mean_count.tolist()
        fails, losses, seconds = (
            self.fails.tolist(),
            self.losses.tolist(),
            (lengths / 1000).tolist(),
        )
        user_d, user_c = err[0][0].tolist(), err[0][1].tolist()
        music_d, music_c = err[1][0].tolist(), err[1][1].tolist()
        names = (*DRIVES, "wellbeing")
        robot = []
        for i in range(n):
            m: dict[str, Any] = {"period_s": seconds[i]}
            for j, name in enumerate(names):
                m[name] = {"mean": mean[i][j], "min": low[i][j], "max": high[i][j]}
            m["share"] = dict(zip((*BEHAVIOURS, "idle"), share_l[i], strict=True))
            m["behaviours"] = n_end[i]
            m["failures"] = fails[i]
            m["losses"] = losses[i]
            m["reward"] = reward[i]
            m["with_robot"] = {"someone": someone_l[i], "count": count_l[i]}
            m["people"] = {k: v[i] for k, v in people.items()}
            m["perception"] = {
                "user_miss": user_d[i][MISS],
                "user_false": user_d[i][FALSE],
                "music_miss": music_d[i][MISS],
                "music_false": music_d[i][FALSE],
                "misses": int(user_c[i][MISS] + music_c[i][MISS]),
                "false_detections": int(user_c[i][FALSE] + music_c[i][FALSE]),
            }
            robot.append(m)
        learners = []
        if learner:
            steps = self.n_steps.tolist()
            div = np.maximum(self.n_steps, 1)
            temp = (self.temperature / div).tolist()
            rew = (self.step_reward / div).tolist()
            for i in range(n):
                learners.append(
                    {"period_s": seconds[i], "updates": steps[i], "temperature": temp[i],
                     "reward": rew[i]}
                )  # fmt: skip
        return robot, learners
