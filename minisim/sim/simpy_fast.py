"""Every use of SimPy's private internals, in one module.

The hot paths skip SimPy's public layers where each is a Python call per use: the ``env.now``
property (read at every event), ``env.timeout`` (``Timeout.__init__`` then
``Environment.schedule``, ~15 % of what a timeout costs; or a lighter :class:`Wakeup`),
``Environment.step`` per event (:func:`run_until`) and an interrupt's exception (:func:`redirect`).
Doing so relies on private names,
listed below and checked when this module is imported, against a real :class:`simpy.Environment`
and :class:`simpy.events.Timeout`: if SimPy changed them, importing minisim fails with
:class:`SimPyInternalsChanged`, naming what is missing and the supported range
(:data:`SUPPORTED`, the pin in pyproject.toml). Nothing else in minisim touches SimPy's private
names; callers use :func:`now`, :func:`fast_timeout`, :func:`urgent_timeout`,
:func:`schedule_succeeded`, :func:`run_until`, :func:`redirect`, and the wake-ups of
:func:`sleep`, :func:`call_later` and :func:`call_urgent`.

What is relied on (SimPy 4.1):

- ``Environment._now`` (the time behind ``now``), ``Environment._queue`` (the event heap, a list
  of ``(time, priority, event id, event)``) and ``Environment._eid`` (the counter behind the event
  ids): ``Environment.schedule`` is ``heappush(_queue, (_now + delay, priority, next(_eid),
  event))``.
- ``Environment.run(until=t)`` for a number t queues an until-event at ``(t, URGENT, next id)``
  and processes events (``Environment.step``: pop the heap's head, set ``_now``, take the event's
  callbacks, set them to None, call each, crash on a failed event not ``_defused``) until that
  event comes up; :func:`run_until` does the same without building the event or calling
  ``step`` per event.
- ``process.interrupt(cause)`` queues an ``Interruption`` at ``(now, URGENT, next id)`` that,
  when processed, removes ``process._resume`` from the callbacks of the event the process waits
  for and resumes the process with an :class:`~simpy.exceptions.Interrupt` to throw;
  :func:`redirect` queues a wake-up there that resumes the waiters of an event with a value
  instead (no exception to build, copy and throw).
- Of an event that comes up, ``Environment.step`` (and :func:`run_until`) reads ``callbacks``
  and ``_ok`` (``_defused`` and ``_value`` only of a failed one), and a process waiting for it
  (``Process._resume``) reads ``_ok``, ``_value`` and ``callbacks``: a :class:`Wakeup` is an
  event that has succeeded with the value None and has only those.
- ``Timeout.__init__`` sets exactly ``env``, ``callbacks``, ``_value``, ``_delay`` and ``_ok``
  (SimPy inlines ``Event.__init__`` there); a Timeout built with ``object.__new__`` and those
  five fields is one SimPy built. ``Event._ok`` and ``Event._value`` are what ``succeed`` sets.
"""

from __future__ import annotations

from collections.abc import Callable
from heapq import heappop, heappush
from importlib.metadata import PackageNotFoundError, version
from operator import attrgetter
from typing import Any

import simpy
from simpy.events import NORMAL, URGENT, Event, Timeout

#: The SimPy versions these internals are known to hold for (pyproject.toml pins the same).
SUPPORTED = "simpy>=4.1,<5"

#: Private fields of ``simpy.Environment`` read or used here.
ENVIRONMENT_FIELDS = ("_now", "_queue", "_eid")

#: The fields ``Timeout.__init__`` sets: :func:`fast_timeout` sets all of them, and only them.
TIMEOUT_FIELDS = ("env", "callbacks", "_value", "_delay", "_ok")

#: Private fields of ``simpy.events.Event`` that :func:`schedule_succeeded` sets.
EVENT_FIELDS = ("_ok", "_value")


class SimPyInternalsChanged(ImportError):
    """The installed SimPy lacks (or changed) an internal that minisim relies on."""


def _installed() -> str:
    try:
        return version("simpy")
    except PackageNotFoundError:  # pragma: no cover - SimPy imported from a source tree
        return getattr(simpy, "__version__", "unknown")


def _fail(what: str) -> SimPyInternalsChanged:
    return SimPyInternalsChanged(
        f"minisim relies on SimPy's private {what}, but the installed simpy {_installed()} "
        f"does not have it; minisim supports {SUPPORTED} (see minisim/sim/simpy_fast.py)"
    )


def check_simpy(
    environment: type = simpy.Environment, timeout: type = Timeout, event: type = Event
) -> None:
    """Raise :class:`SimPyInternalsChanged` unless ``environment``, ``timeout`` and ``event``
    still hold the private names this module uses, with the meaning it gives them.

    Builds one environment, one timeout and one event the public way and looks at what SimPy
    made of them.
    """
    env = environment()
    for name in ENVIRONMENT_FIELDS:
        if not hasattr(env, name):
            raise _fail(f"attribute {environment.__name__}.{name}")
    if not isinstance(env._queue, list):
        raise _fail(f"event heap {environment.__name__}._queue (a list)")
    t = timeout(env, 3)
    for name in TIMEOUT_FIELDS:
        if not hasattr(t, name):
            raise _fail(f"attribute {timeout.__name__}.{name}")
    extra = sorted(set(vars(t)) - set(TIMEOUT_FIELDS))
    if extra:
        raise _fail(
            f"Timeout layout ({', '.join(TIMEOUT_FIELDS)}): "
            f"{timeout.__name__} also sets {', '.join(extra)}"
        )
    if len(env._queue) != 1 or env._queue[0][:2] != (env._now + 3, NORMAL):
        raise _fail(f"heap entry layout (time, priority, id, event) in {environment.__name__}")
    _, _, eid, queued = env._queue[0]
    if queued is not t or not isinstance(eid, int) or next(env._eid) != eid + 1:
        raise _fail(f"heap entry layout (time, priority, id, event) in {environment.__name__}")
    env.step()
    if env._now != 3 or env.now != 3:
        raise _fail(f"attribute {environment.__name__}._now (the time behind now)")

    got = []

    def sleeper():
        got.append((yield sleep(env, 2)))

    env.process(sleeper())
    call_later(env, 1, lambda w: got.append(("called", w.callbacks)))
    while env._queue:
        env.step()
    if got != [("called", None), None] or env._now != 5:
        raise _fail(f"event loop reading only callbacks/_ok/_value of {environment.__name__}")
    e = event(env)
    e.succeed("x")
    for name in EVENT_FIELDS:
        if not hasattr(e, name):
            raise _fail(f"attribute {event.__name__}.{name}")
    if e._ok is not True or e._value != "x":
        raise _fail(f"attributes {event.__name__}._ok/_value (what succeed() sets)")


#: ``now(env)`` is ``env.now``: a C-level read of ``env._now``, not the property's Python call.
now: Callable[[simpy.Environment], Any] = attrgetter("_now")

_new = object.__new__


def _timeout_at(priority: int) -> Callable[[simpy.Environment, int], Timeout]:
    """A builder of Timeouts queued at ``priority``: the fields and heap entry SimPy's own
    ``Timeout.__init__`` and ``Environment.schedule`` would make, without their two Python calls
    (the priority is a closure cell: as cheap to read as a global)."""

    def timeout(env: simpy.Environment, delay: int) -> Timeout:
        if delay < 0:
            raise ValueError(f"Negative delay {delay}")
        t = _new(Timeout)
        t.env = env
        t.callbacks = []
        t._value = None
        t._delay = delay
        t._ok = True
        heappush(env._queue, (env._now + delay, priority, next(env._eid), t))
        return t

    return timeout


#: ``env.timeout(delay)``: the same Timeout, scheduled the same way (NORMAL priority, the next
#: event id).
fast_timeout = _timeout_at(NORMAL)
#: A Timeout processed before the NORMAL events of its instant (what
#: ``env.schedule(timeout, URGENT, delay)`` would queue).
urgent_timeout = _timeout_at(URGENT)


class Wakeup:
    """An event that has succeeded with the value None, reduced to what SimPy reads of one that
    comes up (module docstring): ``callbacks``, and ``_ok`` and ``_value`` as class constants.
    A process may wait for it (:func:`sleep`) or it may call functions (:func:`call_later`);
    it is queued at once, as a Timeout is, for half the cost of building one."""

    __slots__ = ("callbacks",)
    _ok = True
    _value = None


def _wakeup_at(priority: int) -> Callable[..., Wakeup]:
    def call_later(
        env: simpy.Environment, delay: int, callback: Callable[[Wakeup], object] | None = None
    ) -> Wakeup:
        if delay < 0:
            raise ValueError(f"Negative delay {delay}")
        w = _new(Wakeup)
        w.callbacks = [] if callback is None else [callback]
        heappush(env._queue, (env._now + delay, priority, next(env._eid), w))
        return w

    return call_later


#: ``call_later(env, delay, callback)``: ``callback(event)`` when a wake-up queued as
#: ``env.timeout(delay)`` would be (NORMAL priority, the next event id) comes up.
call_later = _wakeup_at(NORMAL)
#: ``call_urgent(env, delay, callback)``: the same at URGENT priority.
call_urgent = _wakeup_at(URGENT)


def sleep(env: simpy.Environment, delay: int) -> Wakeup:
    """``yield sleep(env, delay)`` in a process: waits as for ``env.timeout(delay)`` (the same
    heap entry), resumed with None. (``call_later(env, delay)`` without its call.)"""
    if delay < 0:
        raise ValueError(f"Negative delay {delay}")
    w = _new(Wakeup)
    w.callbacks = []
    heappush(env._queue, (env._now + delay, NORMAL, next(env._eid), w))
    return w


class _Redirected(Wakeup):
    """A wake-up with a value of its own (:func:`redirect`)."""

    __slots__ = ("_value",)


def redirect(env: simpy.Environment, event: Wakeup, value: object = None) -> None:
    """Whatever waits for ``event`` (its callbacks: a process, functions) is handed to a wake-up
    that comes up now, at URGENT priority, with ``value``; ``event`` comes up later doing
    nothing. For a process waiting for it, that is ``process.interrupt()`` (queued where the
    interruption would be) handing it a value instead of throwing; the caller knows who waits."""
    w = _new(_Redirected)
    w.callbacks, event.callbacks = event.callbacks, []
    w._value = value
    heappush(env._queue, (env._now, URGENT, next(env._eid), w))


def schedule_succeeded(event: Event, value: object, priority: int, delay: int = 0) -> Event:
    """Trigger ``event`` as succeeded with ``value`` and schedule it ``delay`` from now at
    ``priority``: ``event.succeed(value)`` with a priority and a delay of one's choosing
    (``succeed`` always uses NORMAL and no delay)."""
    if event._value is not simpy.events.PENDING:
        raise RuntimeError(f"{event} has already been triggered")
    event._ok = True
    event._value = value
    event.env.schedule(event, priority, delay)
    return event


#: The attribute :func:`run_until` sets on the environment it runs: the until-event's key
#: (minisim's own, not SimPy's; absent outside a run_until, which :func:`comes_next` reads).
UNTIL = "_minisim_until"


def comes_next(env: simpy.Environment, delay: int) -> bool:
    """Whether a wake-up ``call_later(env, delay)`` queued now would be the very next event
    :func:`run_until` processes: strictly before the heap's head (a later event id loses a
    tie) and before the run's until-event. If so the wake-up is taken as come up: its event
    id is used, the clock moves to its time and True is returned, and the caller does what
    its callback would (the same events in the same order with the same ids, one heap entry
    fewer: a fixed policy's failed attempts, one after another while nothing else happens).
    False outside a :func:`run_until` (``env.run``), and whenever anything else may come
    first."""
    stop = getattr(env, UNTIL, None)
    t = env._now + delay
    if stop is None or t >= stop[0]:
        return False
    queue = env._queue
    if queue and queue[0][0] <= t:
        return False
    next(env._eid)
    env._now = t
    return True


def run_until(env: simpy.Environment, until: int) -> None:
    """``env.run(until=until)`` for a number: the same events processed in the same order, the
    same event ids used, the clock left at ``until``.

    SimPy queues an until-event at ``(until, URGENT, next id)`` and steps until it comes up: the
    events before it in the heap's order are processed, everything else (NORMAL events at
    ``until``, and URGENT ones queued there after it) waits for the next run. Here that key is
    compared with the heap's head instead, and each event's callbacks are called in this loop
    rather than in one ``Environment.step`` call each.
    """
    if until <= env._now:
        raise ValueError(f"until ({until}) must be greater than the current simulation time")
    stop = (until, URGENT, next(env._eid))  # the until-event's key (it takes an id too)
    # SimPy's until-event also takes a second id when it stops the run (Environment.step
    # queues it again, spent, at priority -1, where the next run finds it and does nothing):
    # the same ids, so that every later event gets the id it gets under env.run.
    next(env._eid)
    queue = env._queue
    setattr(env, UNTIL, stop)
    try:
        _process(env, queue, stop)
    finally:
        setattr(env, UNTIL, None)
    env._now = until


def _process(env: simpy.Environment, queue: list, stop: tuple) -> None:
    while queue and queue[0] < stop:
        env._now, _, _, event = heappop(queue)
        callbacks, event.callbacks = event.callbacks, None
        for callback in callbacks:
            callback(event)
        if not event._ok and not hasattr(event, "_defused"):
            # As Environment.step: a failed event nobody defused crashes the run (a copy of
            # its exception, caused by it).
            exc = type(event._value)(*event._value.args)
            exc.__cause__ = event._value
            raise exc


# Checked at import, against the installed SimPy (the module docstring).
check_simpy()
