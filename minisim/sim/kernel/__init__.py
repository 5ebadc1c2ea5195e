"""A fixed policy's run compiled (numba): the same run as the SimPy path, an order faster.

Valuing fixed policies is most of what the oracle's search, a study's checkpoints and the
judging of a run's learners do: thousands of runs of one robot acting by a table in a household
it cannot change. Their SimPy path costs about 8 µs per behaviour, spread over a dozen Python
calls with no hotspot (interpreter overhead); :func:`fixed_run` runs the same events in one
compiled loop (:mod:`minisim.sim.kernel.loop`).

Why it is the same run, to the bit (``tests/test_kernel.py`` compares the value figures and the
states asked on households of every bundled scenario, and on perception, hold and music
settings that exercise each rule):

- the household is drawn by the SimPy path's own code (people's intervals, D-27's windowed
  bursts) and the rest of the randomness (behaviour durations, bursts) from the same
  Generators, in blocks of the same size drawn in the same order (numba's Generator draws as
  NumPy's and shares its state);
- the loop queues its events as the SimPy path does, ordered by (time, priority, order queued),
  so events at one instant run in the same order; events the SimPy path queues to do nothing
  (a sensor's wake-up planned under an earlier truth) are left out, which changes no order;
- the drive clock is the exact integrator's closed form on the same fixed-point integers, the
  floats (deficits, Eq. 7, Eq. 9, Eq. 10, the sums) are the same operations in the same order,
  and sums follow the builtin ``sum`` (Neumaier's since Python 3.12) as the tally does.

What it does not run falls back to SimPy (:func:`unsupported` says why): the tick integrator,
people with misses of their own (D-28), models of another shape, learners. Numba is imported
only here, when a fixed policy is first valued; its compiled code is cached on disk
(``__pycache__``), so only the first process after an install compiles it (about ten seconds).
"""

from __future__ import annotations

from typing import Any

from minisim.sim.kernel.inputs import RANDOM, unsupported

__all__ = ["RANDOM", "HeapOverflow", "fixed_run", "unsupported"]


def __getattr__(name: str) -> Any:
    # The loop itself (and numba) only when a run asks for it: asking what it can run is free.
    if name in ("fixed_run", "HeapOverflow"):
        from minisim.sim.kernel import fixed

        return getattr(fixed, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
