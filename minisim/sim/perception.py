"""Perception of the user and of the music (docs/model.md §10): missed-detection bursts while the
thing is there, false detections while it is not.

Each sensor carries two independent burst sequences, *miss* and *false*, alternating exponential
gaps and bursts whose long-run burst fraction is the scenario's ``miss_rate`` / ``false_rate``.
They are drawn whatever the truth is, and what the robot perceives is

    perceived = truth XOR (a miss burst is active, if truth; a false burst is active, if not)

so the noise never depends on what the robot does: twins see the same perception errors (D-13),
and each sequence has its own stream, so changing the false-detection rate leaves the misses as
they were. The sequences are generated lazily, and the sensor only wakes at the boundaries of the
sequence that matters now (misses while the thing is there, false detections while it is not):
a miss burst while nobody is with the robot costs nothing.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import simpy

from minisim.model.config import DAY
from minisim.rng import Stream
from minisim.sim.simpy_fast import Wakeup, call_later, now

NEVER = float("inf")


class _DrawnBursts:
    """What every drawn burst sequence shares: ``[start, end)`` is the current or next burst,
    ``_next()`` draws the one after it."""

    __slots__ = ()

    def _next(self) -> None:  # pragma: no cover - each sequence draws its own
        raise NotImplementedError

    def active(self, t: int) -> bool:
        """Whether a burst covers instant ``t``."""
        while self.end <= t:
            self._next()
        return self.start <= t

    def next_change(self, t: int) -> float:
        """The first instant after ``t`` at which :meth:`active` changes (NEVER if none)."""
        return self.end if self.active(t) else self.start


class RandomBursts(_DrawnBursts):
    """Bursts of mean ``mean_burst_ms`` covering ``fraction`` of the time, from ``stream``.

    Gaps have mean ``burst * (1 - f) / f``, so the long-run burst fraction is f; times are whole
    ms and a burst lasts at least 1 ms. The current burst is ``[start, end)``; queries must come
    in non-decreasing time (simulated time only moves forward).
    """

    __slots__ = ("_stream", "_gap", "_burst", "start", "end")

    def __init__(self, fraction: float, mean_burst_ms: int, stream: Stream) -> None:
        self._stream = stream
        self._burst = mean_burst_ms
        if fraction <= 0:
            self.start = self.end = NEVER
            return
        self._gap = mean_burst_ms * (1 - fraction) / fraction
        self.end = 0
        self._next()

    def _next(self) -> None:
        self.start = self.end + round(self._stream.exponential(self._gap))
        self.end = self.start + max(1, round(self._stream.exponential(self._burst)))


class WindowedBursts(_DrawnBursts):
    """:class:`RandomBursts` whose fraction and mean burst length change with the time of day:
    ``windows`` are ``(start_ms, end_ms, fraction, mean_burst_ms)`` after midnight (``end`` past
    24 h crosses midnight; they do not overlap), the base values hold outside them; the run
    starts ``start_tod_ms`` after midnight.

    D-27: gaps are exponential, hence memoryless, so at a window boundary the running gap is
    drawn again with the new window's values: burst starts are a Poisson process whose rate is
    the window's, exactly. A burst running across a boundary keeps the length drawn when it
    started (a person missed at 19:59 is not suddenly seen at 20:00).
    """

    __slots__ = ("_stream", "_base", "_windows", "_bounds", "_tod", "_none", "start", "end")

    def __init__(
        self,
        fraction: float,
        mean_burst_ms: int,
        windows: Iterable[tuple[int, int, float, int]],
        start_tod_ms: int,
        stream: Stream,
    ) -> None:
        self._stream = stream
        self._base = (fraction, mean_burst_ms)
        self._windows = tuple(windows)
        self._bounds = sorted({b % DAY for w in self._windows for b in (w[0], w[1])})
        self._tod = start_tod_ms
        #: No burst anywhere in the day (every fraction 0): none ever, not a search for one
        #: across every window boundary to the end of time.
        self._none = fraction <= 0 and all(w[2] <= 0 for w in self._windows)
        self.end = 0
        self._next()

    def _params(self, t: float) -> tuple[float, int]:
        tod = (self._tod + t) % DAY
        for start, end, fraction, mean in self._windows:
            if start <= tod < end or start <= tod + DAY < end:
                return fraction, mean
        return self._base

    def _boundary_after(self, t: float) -> float:
        tod = (self._tod + t) % DAY
        ahead = [(b - tod) % DAY or DAY for b in self._bounds]
        return t + min(ahead) if ahead else NEVER

    def _next(self) -> None:
        if self._none:
            self.start = self.end = NEVER
            return
        p = self.end
        while True:
            fraction, mean = self._params(p)
            boundary = self._boundary_after(p)
            if fraction <= 0:
                if boundary == NEVER:
                    self.start = self.end = NEVER
                    return
                p = boundary
                continue
            gap = self._stream.exponential(mean * (1 - fraction) / fraction)
            if p + gap >= boundary:
                p = boundary  # memoryless: the gap starts again under the next window's values
                continue
            self.start = round(p + gap)
            self.end = self.start + max(1, round(self._stream.exponential(mean)))
            return


class ScriptedBursts:
    """Bursts at given ``[start, end)`` intervals (sorted, disjoint): scripted perception faults."""

    __slots__ = ("_spans", "_i", "start", "end")

    def __init__(self, spans: Iterable[tuple[int, int]]) -> None:
        self._spans = sorted(spans)
        self._i = 0
        self._load()

    def _load(self) -> None:
        if self._i < len(self._spans):
            self.start, self.end = self._spans[self._i]
        else:
            self.start = self.end = NEVER

    def active(self, t: int) -> bool:
        while self.end <= t:
            self._i += 1
            self._load()
        return self.start <= t

    def next_change(self, t: int) -> float:
        return self.end if self.active(t) else self.start


NO_BURSTS = ScriptedBursts(())


class Sensor:
    """One sensor: the truth, its two burst sequences and what is perceived.

    ``on_change(perceived)`` is called whenever the perceived value flips.
    """

    __slots__ = (
        "env",
        "name",
        "truth",
        "perceived",
        "miss",
        "false",
        "on_change",
        "_timer",
        "_on_timer",
    )

    def __init__(self, env: simpy.Environment, name: str, on_change: Callable[[bool], None]):
        self.env = env
        self.name = name
        self.truth = False
        self.perceived = False
        self.miss: RandomBursts | ScriptedBursts = NO_BURSTS
        self.false: RandomBursts | ScriptedBursts = NO_BURSTS
        self.on_change = on_change
        self._timer: Wakeup | None = None
        self._on_timer = self._refresh  # one bound method for every wake-up

    def set_noise(
        self, miss: RandomBursts | ScriptedBursts, false: RandomBursts | ScriptedBursts
    ) -> None:
        """Install the burst sequences (at elaboration, before the run starts)."""
        self.miss, self.false = miss, false
        self._refresh()

    def set_truth(self, truth: bool) -> None:
        if truth != self.truth:
            self.truth = truth
            timer = self._timer
            if timer is not None and timer.callbacks:
                # The wake-up planned under the earlier truth: let it come up doing nothing.
                timer.callbacks.clear()
            self._refresh()

    def _refresh(self, _event: Wakeup | None = None) -> None:
        if _event is not None and _event is not self._timer:
            return  # a wake-up planned under an earlier truth
        t = now(self.env)
        bursts = self.miss if self.truth else self.false
        if bursts.end <= t:
            bursts.active(t)  # move on to the burst covering or following t
        active = bursts.start <= t  # bursts.active(t), without the call when it is current
        perceived = self.truth != active
        nxt = bursts.end if active else bursts.start  # bursts.next_change(t), one call less
        if nxt != NEVER:
            self._timer = call_later(self.env, nxt - t, self._on_timer)
        else:
            self._timer = None
        if perceived != self.perceived:
            self.perceived = perceived
            self.on_change(perceived)
