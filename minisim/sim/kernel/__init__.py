"""The SimPy path's run compiled (numba): the same run, to the bit, an order faster.

Two kinds of run use it. **Fixed policies** (:func:`fixed_run`): valuing them is most of what
the oracle's search, a study's checkpoints and the judging of a run's learners do, thousands
of runs of one robot acting by a table in a household it cannot change. **Learning runs that
nobody watches** (:class:`~minisim.sim.kernel.learning.LearningWorld`, through
``Simulation(engine="kernel")``): a sweep's or a study's untraced runs, where Q-learning,
Q(λ) and Dyna-Q+ learn in the loop (:mod:`minisim.sim.kernel.learners`) and what the SimPy
path hands the tally is replayed into the same tally. Their SimPy path costs about 8 µs per
behaviour for a fixed policy and 23 µs with three learners, spread over dozens of Python
calls with no hotspot but Dyna-Q+'s planning; the loop (:mod:`minisim.sim.kernel.loop`) runs
the same events in one compiled function.

Why it is the same run, to the bit (``tests/test_kernel.py`` and
``tests/test_kernel_learning.py`` compare figures, steps, samples, the learners' tables,
models and random streams on every bundled scenario, and on perception, hold, music and
learner settings that exercise each rule):

- the household is drawn by the SimPy path's own code (people's intervals, D-27's windowed
  bursts) and the rest of the randomness (behaviour durations, bursts, each learner's
  choices and planning) from the same Generators, in blocks of the same size drawn in the
  same order (numba's Generator draws as NumPy's and shares its state);
- the loop queues its events as the SimPy path does, ordered by (time, priority, order queued),
  so events at one instant run in the same order; events the SimPy path queues to do nothing
  (a sensor's wake-up planned under an earlier truth) are left out, which changes no order;
- the drive clock is the exact integrator's closed form on the same fixed-point integers, the
  floats (deficits, Eq. 7, Eq. 9, Eq. 10, the sums, every learner update) are the same
  operations in the same order, and sums follow the builtin ``sum`` (Neumaier's since Python
  3.12) as the tally does.

What it does not run falls back to SimPy (:func:`unsupported` and
:func:`learning_unsupported` say why): the tick integrator, people with misses of their own
(D-28), models of another shape, D-17's Boltzmann planning, fixed agents among learners, more
than eight learners in one world, and any run with a subscriber (a trace) or an outside agent.
Numba is imported only here, when the loop is first used; its compiled code is cached on disk
(``__pycache__``; :mod:`minisim.sim.kernel.freshness` keeps that cache true to the sources),
so only the first process after an install or a change compiles it (about half a minute).
"""

from __future__ import annotations

from typing import Any

from minisim.sim.kernel.inputs import RANDOM, learning_unsupported, unsupported

__all__ = [
    "RANDOM",
    "HeapOverflow",
    "fixed_run",
    "learning_unsupported",
    "unsupported",
    "warm",
]


def warm() -> None:
    """Load both of the loop's compiled forms, a fixed policy's and a learning run's (from
    numba's cache, or compiled if there is none yet): what the worker pools' fork server does
    once before forking, so that no worker pays for it."""
    from minisim.sim.kernel import fixed, learning

    fixed.warm()
    learning.warm()


def __getattr__(name: str) -> Any:
    # The loop itself (and numba) only when a run asks for it: asking what it can run is free.
    if name in ("fixed_run", "HeapOverflow"):
        from minisim.sim.kernel import fixed

        return getattr(fixed, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
