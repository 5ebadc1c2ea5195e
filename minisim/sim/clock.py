"""The drive clock (docs/model.md §1, D-1): six fixed-point variables — the four drives and the two
stimulus intensities — moving by a per-tick rate on the 0.2-s tick grid.

Simulated time is integer milliseconds; tick k falls at ``k * tick_ms`` (k ≥ 1; t = 0 holds the
initial values). **Order at an instant:** a tick at time t is applied *before* any other event at
t, so a rate changed by an event at t takes effect from the next tick on. Both integrators obey it:

- :class:`ExactClock` never wakes: each reader calls :meth:`sync`, which applies every tick up to
  now in closed form (:func:`minisim.model.drives.advance`).
- :class:`TickClock` is the reference: a SimPy process wakes on every tick, scheduled at SimPy's
  URGENT priority so it runs before the NORMAL events of the same instant, and adds one tick's
  rate with clipping. :meth:`sync` has nothing left to do.

Callers change rates only right after ``sync()``, or one variable's rate with
:meth:`ExactClock.set_rate`, which brings only that variable up to now.

Between two syncs the rates are constant, so the values at any instant in between are known in
closed form: an :class:`ExactClock` can hand out regular samples of them without waking
(:attr:`ExactClock.due_ms`, :meth:`minisim.sim.robot.Robot.sample_lazily`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

import simpy

from minisim.sim.simpy_fast import now, urgent_timeout

#: ``due_ms`` of a clock nobody reads between syncs: later than any run (an int, as times are).
NEVER = sys.maxsize


class ExactClock:
    """Closed-form integration between events (D-1's default integrator).

    ``values`` may be set from outside only before the first tick is applied (sync() keeps
    track of which variables sit on a bound). ``now_ms`` is the time of the last sync(): right
    after one, the current time, without another read of SimPy's clock.
    """

    __slots__ = (
        "env",
        "tick_ms",
        "values",
        "rates",
        "lo",
        "hi",
        "tick",
        "now_ms",
        "_pinned",
        "due_ms",
        "on_due",
    )

    def __init__(
        self,
        env: simpy.Environment,
        tick_ms: int,
        initial: Sequence[int],
        lo: Sequence[int],
        hi: Sequence[int],
    ) -> None:
        self.env = env
        self.tick_ms = tick_ms
        self.values = list(initial)
        self.rates = [0] * len(self.values)
        self.lo = list(lo)
        self.hi = list(hi)
        self.tick = 0  # the tick counter: ticks applied so far
        self.now_ms = 0
        # Per variable, the rate with which sync() last left it on a bound (0 if it did not):
        # while its rate is still that one, it is still there (see sync).
        self._pinned = [0] * len(self.values)
        # A sync at or after ``due_ms`` first calls ``on_due(t)`` with the clock as the last
        # sync left it (the values at ``tick``, the rates in force since): a reader of the
        # values at instants up to t (regular samples), without events of its own.
        self.due_ms = NEVER
        self.on_due: Callable[[int], None] | None = None
        self._start()

    def _start(self) -> None:
        """Start whatever process the integrator needs (none: it integrates on demand)."""

    def sync(self) -> None:
        """Apply every tick up to and including the current instant."""
        # now(): a C-level read of SimPy's field behind the env.now property, which would be a
        # Python call (this runs at every event).
        self.now_ms = t = now(self.env)
        if t >= self.due_ms:
            self.on_due(t)  # type: ignore[misc]
        now_tick = t // self.tick_ms
        k = now_tick - self.tick
        if k:
            # drives.advance inlined (test_drives checks the formula, test_simulation that both
            # integrators agree), skipping each variable that the last computation left on the
            # bound its rate pushes it into, if its rate is still that one: it is still there
            # (rates change only right after a sync, so no tick since has moved it otherwise).
            # That is most of them, most of the time (a stimulus decayed to 0, a drive at 0).
            v, lo, hi, pinned = self.values, self.lo, self.hi, self._pinned
            i = 0
            for ri in self.rates:  # not enumerate(): no (i, ri) tuple per variable
                # (a zero rate is never pinned: it skips here too, unless the variable was
                # pinned with another rate, when it is recomputed once, unchanged)
                if ri != pinned[i]:
                    x = v[i] + k * ri
                    # Past a bound, it went there with this rate and stays; exactly on one, it
                    # may have come from the other side (set_rate's lines), so it is not pinned.
                    if x < lo[i]:
                        v[i] = lo[i]
                        pinned[i] = ri
                    elif x > hi[i]:
                        v[i] = hi[i]
                        pinned[i] = ri
                    else:
                        v[i] = x
                        pinned[i] = 0
                i += 1  # noqa: SIM113
            self.tick = now_tick

    def set_rate(self, i: int, rate: int) -> None:
        """Change variable i's rate from now on (from the next tick), without a sync of the
        others: what ``sync(); rates[i] = rate`` does, for one variable.

        The variable is brought to now and kept as the line the new rate draws through that
        point, written as its (virtual, maybe out-of-bounds) value at ``tick``, where the others
        are, so that the next sync's closed form, clipped, gives its values from now on. A
        variable the new rate pushes into the bound it sits on stays there (pinned, as sync()
        leaves one). ``values[i]`` is therefore its value only after the next sync(), which
        every reader does first; lazy readers (``on_due``) are served before the change.
        """
        t = now(self.env)
        if t >= self.due_ms:
            self.on_due(t)  # type: ignore[misc]
        d = t // self.tick_ms - self.tick  # ticks from the others' tick to now
        v, pinned = self.values, self._pinned
        x, ri = v[i], self.rates[i]
        lo, hi = self.lo[i], self.hi[i]
        if d and ri and ri != pinned[i]:
            x += d * ri
            x = lo if x <= lo else hi if x >= hi else x
        # x: the value now, on the tick grid
        if (rate > 0 and x >= hi) or (rate < 0 and x <= lo):
            v[i] = x
            pinned[i] = rate
        else:
            v[i] = x - d * rate
            pinned[i] = 0
        self.rates[i] = rate


class ExactClock6(ExactClock):
    """:class:`ExactClock` for six variables (the robot's four drives and two stimuli), its
    sync() loop unrolled: the same arithmetic, a third fewer steps, at every behaviour's end."""

    __slots__ = ()

    def sync(self) -> None:
        """Apply every tick up to and including the current instant."""
        self.now_ms = t = now(self.env)
        if t >= self.due_ms:
            self.on_due(t)  # type: ignore[misc]
        now_tick = t // self.tick_ms
        k = now_tick - self.tick
        if k:
            # ExactClock.sync's loop, one block per variable.
            v, lo, hi, p = self.values, self.lo, self.hi, self._pinned
            r0, r1, r2, r3, r4, r5 = self.rates
            if r0 != p[0]:
                x = v[0] + k * r0
                if x < lo[0]:
                    v[0], p[0] = lo[0], r0
                elif x > hi[0]:
                    v[0], p[0] = hi[0], r0
                else:
                    v[0], p[0] = x, 0
            if r1 != p[1]:
                x = v[1] + k * r1
                if x < lo[1]:
                    v[1], p[1] = lo[1], r1
                elif x > hi[1]:
                    v[1], p[1] = hi[1], r1
                else:
                    v[1], p[1] = x, 0
            if r2 != p[2]:
                x = v[2] + k * r2
                if x < lo[2]:
                    v[2], p[2] = lo[2], r2
                elif x > hi[2]:
                    v[2], p[2] = hi[2], r2
                else:
                    v[2], p[2] = x, 0
            if r3 != p[3]:
                x = v[3] + k * r3
                if x < lo[3]:
                    v[3], p[3] = lo[3], r3
                elif x > hi[3]:
                    v[3], p[3] = hi[3], r3
                else:
                    v[3], p[3] = x, 0
            if r4 != p[4]:
                x = v[4] + k * r4
                if x < lo[4]:
                    v[4], p[4] = lo[4], r4
                elif x > hi[4]:
                    v[4], p[4] = hi[4], r4
                else:
                    v[4], p[4] = x, 0
            if r5 != p[5]:
                x = v[5] + k * r5
                if x < lo[5]:
                    v[5], p[5] = lo[5], r5
                elif x > hi[5]:
                    v[5], p[5] = hi[5], r5
                else:
                    v[5], p[5] = x, 0
            self.tick = now_tick


class TickClock(ExactClock):
    """Reference integrator that wakes on every tick (``[model] integrator = "tick"``)."""

    __slots__ = ()

    def _start(self) -> None:
        self.env.process(self._run())

    def _run(self):
        env, tick_ms = self.env, self.tick_ms
        while True:
            yield urgent_timeout(env, tick_ms)
            self.sync()

    def sync(self) -> None:
        """Apply due ticks one at a time, clipping after each (the reference arithmetic).

        The process calls this at every tick, before the NORMAL events of that instant (URGENT
        priority), so readers normally find nothing left to do. At the end of a run slice SimPy
        may stop before the tick at that instant is processed; a read then applies it here.
        """
        v, r, lo, hi = self.values, self.rates, self.lo, self.hi
        self.now_ms = t = self.env.now
        while self.tick < t // self.tick_ms:
            for i in range(len(v)):
                x = v[i] + r[i]
                v[i] = lo[i] if x < lo[i] else hi[i] if x > hi[i] else x
            self.tick += 1

    def set_rate(self, i: int, rate: int) -> None:
        """Change variable i's rate from now on: every variable is at now already."""
        self.sync()
        self.rates[i] = rate


def make_clock(
    kind: str,
    env: simpy.Environment,
    tick_ms: int,
    initial: Sequence[int],
    lo: Sequence[int],
    hi: Sequence[int],
) -> ExactClock:
    """The integrator named by ``[model] integrator`` (D-1)."""
    cls = {"exact": ExactClock6 if len(initial) == 6 else ExactClock, "tick": TickClock}[kind]
    return cls(env, tick_ms, initial, lo, hi)
