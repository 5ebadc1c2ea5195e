"""The robot's regular wellbeing samples (the summary's windows, the value, the per-hour series):
a SimPy process that wakes at each sample (:func:`sampler`), or, with the exact integrator, the
same samples computed from the clock's closed form when it next syncs (:class:`LazySamples`).

Apart from :mod:`minisim.sim.robot` because sampling only reads the drive clock: it changes
nothing of the run, so a run samples either way with the same records in the same order.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Sequence

import simpy

from minisim import events as ev
from minisim.model.drives import FIXED as _F
from minisim.sim.clock import ExactClock
from minisim.sim.simpy_fast import sleep


class LazySamples:
    """What :func:`sampler` records, without its process: each sample is computed when the
    clock next syncs at or after its time (or at :meth:`due` by hand, at the end of a slice),
    from the values the closed form gives at that instant (rates are constant between syncs,
    D-1).

    The records are the sampler's, in the same order; only their moment differs. The values at
    an instant do not depend on the events at it (its tick comes first), nor does the sample
    change anything, so the rest of the run is as with the process. Exact integrator only (the
    tick integrator syncs by itself at every tick). Made, it hooks itself to the clock
    (``due_ms``, ``on_due``) from t = 0 on.
    """

    __slots__ = ("_bounds", "_clock", "_every", "_ideals", "_record")

    def __init__(
        self,
        clock: ExactClock,
        ideals: Sequence[float],
        every_ms: int,
        record: Callable[[int, float], None],
    ) -> None:
        self._clock = clock
        self._ideals = tuple(ideals)
        self._every, self._record = every_ms, record
        self._bounds = (*clock.lo[:4], *clock.hi[:4])
        clock.due_ms = 0
        clock.on_due = self.due  # at a sync at t: the samples up to t

    def due(self, last_ms: int) -> None:
        """Record the samples at instants up to ``last_ms`` not yet recorded."""
        # The clock is as the last sync left it, so the drives at tick m are
        # clip(v + (m - tick) * rate), as sync() would compute them there, and the deficits and
        # wellbeing are those of Robot.deficits() and drives.wellbeing (sum() of the four,
        # divided by four), inlined: this loop runs once per sample.
        clock = self._clock
        v0, v1, v2, v3, _, _ = clock.values  # the drives (the stimuli do not count)
        r0, r1, r2, r3, _, _ = clock.rates
        lo0, lo1, lo2, lo3, hi0, hi1, hi2, hi3 = self._bounds
        tick, tick_ms = clock.tick, clock.tick_ms
        i0, i1, i2, i3 = self._ideals
        every, record = self._every, self._record
        t = clock.due_ms
        while t <= last_ms:
            k = t // tick_ms - tick
            x0 = v0 + k * r0
            x1 = v1 + k * r1
            x2 = v2 + k * r2
            x3 = v3 + k * r3
            d = (
                abs((lo0 if x0 <= lo0 else hi0 if x0 >= hi0 else x0) / _F - i0),
                abs((lo1 if x1 <= lo1 else hi1 if x1 >= hi1 else x1) / _F - i1),
                abs((lo2 if x2 <= lo2 else hi2 if x2 >= hi2 else x2) / _F - i2),
                abs((lo3 if x3 <= lo3 else hi3 if x3 >= hi3 else x3) / _F - i3),
            )
            record(t, 100.0 - sum(d) / 4)
            t += every
        clock.due_ms = t


def sampler(
    env: simpy.Environment,
    clock: ExactClock,
    wellbeing: Callable[[], float],
    bus: ev.Bus,
    name: str,
    every_ms: int,
    record: Callable[[int, float], None],
) -> Generator[simpy.Event, object, None]:
    """SimPy process: sample ``wellbeing()`` (which syncs ``clock``) every ``every_ms`` from
    t = 0, handing each ``(t_ms, wellbeing)`` to ``record`` (which keeps what it needs: memory
    stays flat), and to the bus as :class:`~minisim.events.Sample` if a subscriber wants them."""
    emits = bus.wants(ev.Sample)  # a subscriber takes the samples
    while True:
        w = wellbeing()
        t = clock.now_ms  # wellbeing() synced the clock
        record(t, w)
        if emits:
            bus.emit(ev.Sample(t, name, w))
        yield sleep(env, every_ms)
