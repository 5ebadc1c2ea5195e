"""The records a run emits, and the bus that hands them to subscribers.

Every process reports what happened as one of these records on one :class:`Bus`; subscribers
(the summary, a progress display, later the MCAP writer) are plain callables. A run without
subscribers pays one truth test per would-be record: emitters check ``if bus:`` before building
anything. Times are integer ms of simulated time since the scenario's start; ``robot`` names the
robot that lived it (``"robot"`` in shared mode, the learner id in twins mode, D-13).

Records are msgspec Structs, frozen, not tracked by the garbage collector (they hold only
numbers, strings and tuples of them): one is built in C in a third of an attrs instance's time,
and a list of them is encoded for the trace's writing process (:mod:`minisim.trace.writer`) in
C, as arrays tagged with their type's number; a traced five-day run builds ~100,000. Decoding
such a list as ``list[Record]`` gives the same records back.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable

import msgspec

from minisim.model.drives import FIXED

#: How a behaviour ended (D-6): done, needs missing at its start, needs lost mid-way.
SUCCESS, FAILED, LOST = "success", "failed", "lost"


class _Record(msgspec.Struct, frozen=True, gc=False, array_like=True):
    """What every record is (see the module's docstring)."""


class RunStarted(_Record, tag=0):
    t_ms: int
    scenario: str
    seed: int
    mode: str
    robots: tuple[str, ...]
    learners: tuple[str, ...]


class RunEnded(_Record, tag=1):
    t_ms: int
    interrupted: bool


class Presence(_Record, tag=2):
    """A person arrived (``present``) or left; ``count`` is how many are now with the robot."""

    t_ms: int
    robot: str
    person: str
    present: bool
    count: int


class Perception(_Record, tag=3):
    """What a sensor reports changed. ``truth`` is what is really there at that instant."""

    t_ms: int
    robot: str
    sensor: str
    perceived: bool
    truth: bool

    @property
    def error(self) -> str:
        """``"miss"``, ``"false"`` or ``""`` (correct)."""
        if self.perceived == self.truth:
            return ""
        return "false" if self.perceived else "miss"


class Music(_Record, tag=4):
    t_ms: int
    robot: str
    on: bool


class Drives(_Record, tag=5):
    """The four drives and two stimulus intensities at a change of slope, and their per-tick
    rates from here on (D-1: until the next record every variable moves by its rate on each tick,
    clipped at its bounds).

    ``values_fp``/``rates_fp`` are exact fixed-point integers (:data:`minisim.model.drives.FIXED`
    units
    per drive unit, the clock's own representation); :attr:`values`/:attr:`rates` give floats.
    ``values_fp`` hold at the last tick at or before ``t_ms``.
    """

    t_ms: int
    robot: str
    values_fp: tuple[int, ...]
    rates_fp: tuple[int, ...]

    @property
    def values(self) -> tuple[float, ...]:
        return tuple(x / FIXED for x in self.values_fp)

    @property
    def rates(self) -> tuple[float, ...]:
        return tuple(x / FIXED for x in self.rates_fp)


class BehaviourStarted(_Record, tag=7):
    t_ms: int
    robot: str
    behaviour: int
    state: int
    feasible: bool


class BehaviourEnded(_Record, tag=8):
    """A behaviour ended and the robot decides again: one record per step of its life.

    The transition ``(state, behaviour, reward, next_state)``; how the behaviour ended
    (``outcome`` is ``"success"``, ``"failed"`` (its needs were missing at the start) or
    ``"lost"`` (they were lost mid-way), D-6); every learner's update from it, in the order of
    the scenario's learners (three in shared mode, D-13, one in twins mode, none for an outside
    agent), each ``(learner, q_before, q_after, alpha, temperature, planning_updates)`` with
    ``temperature`` None for a learner without one; and what the next decision sees: the
    motivations and the wellbeing now (the dominant motivation is ``next_state >> 2``).

    One record where there were three (the end, the updates, the decision, all at this
    instant): each record costs the simulation's process a build and a hand-over to the trace,
    and the writing process a decode and a dispatch.
    """

    t_ms: int
    robot: str
    behaviour: int
    state: int
    next_state: int
    outcome: str
    duration_ms: int
    reward: float
    motivations: tuple[float, ...]
    wellbeing: float
    updates: tuple[tuple[str, float, float, float, float | None, int], ...]

    @property
    def dominant(self) -> int:
        """The dominant motivation at the next decision (the perceived state's top bits)."""
        return self.next_state >> 2


class QTable(_Record, tag=10):
    """A snapshot of one learner's Q table (every ``trace.qtable_every`` and at the end), one
    row per state."""

    t_ms: int
    robot: str
    learner: str
    q: tuple[tuple[float, ...], ...]


class Sample(_Record, tag=11):
    """A regular sample of the wellbeing (metrics.sample_ms)."""

    t_ms: int
    robot: str
    wellbeing: float


Record = (
    RunStarted
    | RunEnded
    | Presence
    | Perception
    | Music
    | Drives
    | BehaviourStarted
    | BehaviourEnded
    | QTable
    | Sample
)


class Bus(list):
    """One stream of records: a list of subscribers, called in subscription order.

    It is a list so that ``if bus:`` — asked before building any record — is a C-level truth test:
    emitters check it ~10 times per behaviour, and a run nobody listens to pays only that. With
    a single subscriber (a traced run: the trace writer) :meth:`emit` *is* that subscriber (or
    its ``sink``), one Python call less per record (~100,000 in the five-day run); subscribe
    through the constructor or :meth:`subscribe`, which keep it bound.

    A subscriber may name the record types it does not take in an ``ignores`` attribute (a
    collection of types): a record no subscriber takes need not be made (:meth:`wants`).

    A subscriber may also offer a ``sink``: a callable that takes the records in its place,
    fixed for its life, such as a list's ``append`` (a call into C where calling the subscriber
    runs a Python frame: measured with callgrind, that frame was a sixth of what tracing added
    to the simulation's process). Such a subscriber hears of its records only at its
    ``slice_ended(t_ms)``, which whoever advances the run calls (:meth:`slice_ended`) once
    every record up to ``t_ms`` is out.
    """

    __slots__ = ("emit", "_slice_hooks")

    def __init__(self, subscribers: Iterable[Callable[[Record], None]] = ()) -> None:
        super().__init__(subscribers)
        self._bind()

    def wants(self, kind: type[Record]) -> bool:
        """Whether some subscriber takes records of ``kind`` (not in its ``ignores``)."""
        return any(kind not in getattr(s, "ignores", ()) for s in self)

    def subscribe(self, subscriber: Callable[[Record], None]) -> None:
        self.append(subscriber)
        self._bind()

    def slice_ended(self, t_ms: int) -> None:
        """The run has emitted every record up to ``t_ms``: tell the subscribers that ask."""
        for hook in self._slice_hooks:
            hook(t_ms)

    def _bind(self) -> None:
        sinks = [getattr(s, "sink", s) for s in self]
        self._slice_hooks = [s.slice_ended for s in self if hasattr(s, "slice_ended")]
        if len(sinks) == 1:
            self.emit: Callable[[Record], None] = sinks[0]
        else:
            self.emit = functools.partial(_emit_all, tuple(sinks))


def _emit_all(sinks: tuple[Callable[[Record], None], ...], record: Record) -> None:
    for sink in sinks:
        sink(record)
