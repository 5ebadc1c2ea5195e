"""minisim.sim.simpy_fast against a real SimPy: its shortcuts queue and resolve what SimPy's public
calls would, and its import check names what a changed SimPy lacks."""

from __future__ import annotations

import re
import tomllib
from importlib.metadata import version
from pathlib import Path

import pytest
import simpy
from simpy.events import NORMAL, URGENT, Timeout

from minisim.sim import simpy_fast as fast

ROOT = Path(__file__).resolve().parent.parent


def prepared() -> simpy.Environment:
    """An environment some way into a run: a non-zero time, used event ids, a non-empty heap."""
    env = simpy.Environment()

    def busy():
        for d in (5, 0, 12, 7):
            yield env.timeout(d)

    env.process(busy())
    env.timeout(1_000)
    env.run(until=17)
    return env


def entries(env: simpy.Environment) -> list[tuple]:
    """The heap's ``(time, priority, id)`` entries and the type of each queued event."""
    return [(t, p, i, type(e)) for t, p, i, e in env._queue]


@pytest.mark.parametrize("delay", [0, 1, 200, 86_400_000])
def test_fast_timeout_queues_the_entry_env_timeout_would(delay):
    a, b = prepared(), prepared()
    assert entries(a) == entries(b)
    ta = a.timeout(delay)
    tb = fast.fast_timeout(b, delay)
    assert entries(a) == entries(b)
    (entry,) = [e[:2] for e in a._queue if e[3] is ta]
    assert entry == (a.now + delay, NORMAL)
    # The same object as SimPy builds: same type, same fields with the same values.
    assert type(tb) is Timeout
    assert {k: v for k, v in vars(ta).items() if k != "env"} == {
        k: v for k, v in vars(tb).items() if k != "env"
    }
    assert tb.env is b
    # Both resolve alike: triggered at once, processed at their time, value None.
    for t in (ta, tb):
        assert t.triggered and t.ok and not t.processed
    a.run(until=a.now + delay + 1)
    b.run(until=b.now + delay + 1)
    assert ta.processed and tb.processed
    assert ta.value is tb.value is None
    assert entries(a) == entries(b)


def test_urgent_timeout_queues_what_schedule_at_urgent_would():
    a, b = prepared(), prepared()
    reference = a.event()
    a.schedule(reference, URGENT, 200)
    t = fast.urgent_timeout(b, 200)
    assert [e[:3] for e in a._queue] == [e[:3] for e in b._queue]
    assert type(t) is Timeout and t.triggered and t.ok and t._delay == 200


def test_urgent_timeout_runs_before_normal_events_of_its_instant():
    env = simpy.Environment()
    order = []
    normal = env.timeout(200)  # scheduled first, so a NORMAL tie would put it first
    normal.callbacks.append(lambda e: order.append("normal"))
    urgent = fast.urgent_timeout(env, 200)
    urgent.callbacks.append(lambda e: order.append("urgent"))
    env.run()
    assert order == ["urgent", "normal"]


def test_negative_delays_are_refused_like_env_timeout():
    env = simpy.Environment()
    with pytest.raises(ValueError, match="Negative delay -1"):
        env.timeout(-1)
    for make in (fast.fast_timeout, fast.urgent_timeout):
        with pytest.raises(ValueError, match="Negative delay -1"):
            make(env, -1)
    assert env._queue == []


def _life(env: simpy.Environment, wait, log: list):
    """Processes that wait, get interrupted while waiting, and read the time."""

    def sleeper(name, delays):
        for d in delays:
            try:
                value = yield wait(env, d)
                log.append((fast.now(env), name, "woke", value))
            except simpy.Interrupt as i:
                log.append((fast.now(env), name, "interrupted", i.cause))

    p = env.process(sleeper("a", [30, 0, 200, 1_000, 5]))
    env.process(sleeper("b", [200, 30, 30, 0, 1_000]))

    def interrupter():
        yield env.timeout(230)
        p.interrupt("lost")

    env.process(interrupter())
    env.run(until=3_000)
    log.append((env.now, "end", len(env._queue), None))
    return log


def test_a_process_yielding_it_lives_as_with_env_timeout():
    public = _life(simpy.Environment(), lambda env, d: env.timeout(d), [])
    fast_ = _life(simpy.Environment(), fast.fast_timeout, [])
    assert fast_ == public
    assert ("interrupted", "lost") in {(x[2], x[3]) for x in public}


def test_now_reads_env_now():
    env = simpy.Environment(initial_time=7)
    seen = []

    def proc():
        for d in (0, 3, 200):
            seen.append((fast.now(env), env.now))
            yield env.timeout(d)
        seen.append((fast.now(env), env.now))

    env.process(proc())
    env.run()
    assert seen == [(7, 7), (7, 7), (10, 10), (210, 210)]


def test_schedule_succeeded_is_succeed_with_a_priority_and_a_delay():
    a, b = prepared(), prepared()
    ea = a.event()
    ea.succeed("v")
    eb = fast.schedule_succeeded(b.event(), "v", NORMAL)
    assert [e[:3] for e in a._queue] == [e[:3] for e in b._queue]
    assert eb.triggered and eb.ok and eb.value == "v"

    env = simpy.Environment()
    order = []
    env.timeout(50).callbacks.append(lambda e: order.append("normal"))
    fast.urgent_timeout(env, 50).callbacks.append(lambda e: order.append("urgent"))
    first = fast.schedule_succeeded(env.event(), 3, -1, 50)
    first.callbacks.append(lambda e: order.append(("first", e.value, env.now)))
    env.run()
    assert order == [("first", 3, 50), "urgent", "normal"]
    with pytest.raises(RuntimeError, match="already been triggered"):
        fast.schedule_succeeded(first, 4, NORMAL)


def _busy_world(run, until_list):
    """A world with ties at the slice boundaries (NORMAL and URGENT events queued before and
    during a slice, at its end), run slice by slice with ``run(env, until)``: what was
    processed when, and the heap left behind."""
    env = simpy.Environment()
    log = []

    def note(tag):
        return lambda e: log.append((env.now, tag, e.value if e.ok else None))

    def proc(name, delays):
        for d in delays:
            try:
                value = yield env.timeout(d, value=(name, d))
                log.append((env.now, name, value))
            except simpy.Interrupt as i:
                log.append((env.now, name, "interrupted", i.cause))
            # Queued during a slice, at the instant the next slice ends.
            fast.urgent_timeout(env, 100 - env.now % 100).callbacks.append(note("urgent-late"))

    p = env.process(proc("a", [30, 70, 0, 100, 50, 50]))
    env.process(proc("b", [100, 100, 1, 99]))
    for t in (100, 200, 300):
        fast.urgent_timeout(env, t).callbacks.append(note("urgent-early"))
        env.timeout(t).callbacks.append(note("normal"))

    def interrupter():
        yield env.timeout(200)
        p.interrupt("lost")

    env.process(interrupter())
    for until in until_list:
        run(env, until)
        log.append(("slice", until, env.now, next(env._eid)))
    return log, entries(env)


def test_run_until_processes_what_env_run_until_would():
    slices = [100, 200, 250, 300, 1_000]
    public, left = _busy_world(lambda env, t: env.run(until=t), slices)
    fast_, fast_left = _busy_world(fast.run_until, slices)
    # The same events at the same times in the same order, the same event ids taken.
    assert fast_ == public
    assert [x for x in public if x[0] == "slice"][-1] == ("slice", 1_000, 1_000, 48)
    # SimPy leaves its spent until-event queued (a no-op the next run pops first); nothing else.
    assert fast_left == []
    assert len(left) == 1 and left[0][:2] == (1_000, -1) and left[0][3] is simpy.Event


def test_run_until_refuses_a_past_end_and_crashes_on_a_failed_event_like_env_run():
    env = simpy.Environment()
    env.run(until=5)
    with pytest.raises(ValueError, match="must be greater"):
        fast.run_until(env, 5)

    def boom():
        yield env.timeout(1)
        raise KeyError("x")

    for run in (lambda e, t: e.run(until=t), fast.run_until):
        env = simpy.Environment()
        env.process(boom())
        with pytest.raises(KeyError) as info:
            run(env, 10)
        assert isinstance(info.value.__cause__, KeyError) and env.now == 1
    # An empty heap: the clock still moves to the end.
    env = simpy.Environment()
    fast.run_until(env, 42)
    assert env.now == 42 and env._queue == []


def test_redirect_hands_a_sleeping_process_a_value_where_an_interrupt_would():
    """Processes sleeping on wake-ups, woken by redirecting them (and, for the reference,
    interrupted), amid ties: the same log, the same heap, callbacks moved along."""

    def world(redirected):
        env = simpy.Environment()
        log = []
        waits = {}

        def sleeper(name, delays):
            for d in delays:
                waits[name] = w = fast.sleep(env, d)
                try:
                    value = yield w
                except simpy.Interrupt as i:
                    value = i.cause
                log.append((env.now, name, value))

        procs = {n: env.process(sleeper(n, ds)) for n, ds in [("a", [100, 0, 50]), ("b", [100, 9])]}

        def interrupter():
            yield env.timeout(100)
            for name in ("a", "b"):
                if redirected:
                    fast.redirect(env, waits[name], "lost")
                else:
                    procs[name].interrupt("lost")
            fast.call_urgent(env, 0, lambda e: log.append((env.now, "urgent")))
            yield env.timeout(0)
            log.append((env.now, "interrupter"))

        env.process(interrupter())
        env.run(until=1_000)
        return log, [e[:3] for e in env._queue]

    assert world(True) == world(False)
    assert (100, "a", "lost") in world(True)[0]
    env = simpy.Environment()
    called = []
    w = fast.call_later(env, 10, lambda e: called.append(("was", e._value)))
    fast.redirect(env, w, 7)
    env.run(until=20)
    assert called == [("was", 7)] and w.callbacks is None


def _waking_world(sleep, later, urgent):
    """Processes sleeping and callbacks called, with ties at every instant, interrupted (SimPy's
    interrupts) while they sleep: the log of who ran when, with what."""
    env = simpy.Environment()
    log = []

    def sleeper(name, delays):
        for d in delays:
            try:
                value = yield sleep(env, d)
            except simpy.Interrupt as i:
                value = ("interrupt", i.cause)
            log.append((env.now, name, value))
            later(env, d % 3, lambda e, n=name: log.append((env.now, n, "later")))
            urgent(env, 0, lambda e, n=name: log.append((env.now, n, "urgent")))

    a = env.process(sleeper("a", [100, 0, 50, 200, 3]))
    b = env.process(sleeper("b", [100, 100, 1, 49]))

    def interrupter():
        yield env.timeout(100)
        a.interrupt("now")
        yield env.timeout(50)
        b.interrupt("woken")

    env.process(interrupter())
    env.run(until=1_000)
    return log, [e[:3] for e in env._queue]


def test_wakeups_come_up_where_timeouts_would():
    def timeout(env, d):
        return env.timeout(d)

    def later(env, d, fn):
        env.timeout(d).callbacks.append(fn)

    def urgent(env, d, fn):
        fast.urgent_timeout(env, d).callbacks.append(fn)

    public = _waking_world(timeout, later, urgent)
    assert _waking_world(fast.sleep, fast.call_later, fast.call_urgent) == public
    assert ("interrupt", "now") in [x[2] for x in public[0]]
    assert ("interrupt", "woken") in [x[2] for x in public[0]]
    # The same heap entries as the Timeouts they stand for.
    a, b = prepared(), prepared()
    a.timeout(7)
    fast.sleep(b, 7)
    fast.urgent_timeout(a, 0)
    fast.call_urgent(b, 0, print)
    assert [e[:3] for e in a._queue] == [e[:3] for e in b._queue]
    with pytest.raises(ValueError, match="Negative delay -1"):
        fast.call_later(b, -1, print)


# ----------------------------------------------------------------------------- the import check
def test_the_installed_simpy_passes_the_check():
    fast.check_simpy()
    assert fast.ENVIRONMENT_FIELDS == ("_now", "_queue", "_eid")
    assert set(fast.TIMEOUT_FIELDS) == set(vars(simpy.Environment().timeout(1)))


class NoEid(simpy.Environment):
    """An environment whose event-id counter has another name (as a future SimPy might)."""

    def __init__(self):
        super().__init__()
        del self._eid


class NoDelay(Timeout):
    def __init__(self, env, delay, value=None):
        super().__init__(env, delay, value)
        del self._delay


class MoreFields(Timeout):
    def __init__(self, env, delay, value=None):
        super().__init__(env, delay, value)
        self._cancelled = False


class OtherEntries(simpy.Environment):
    """An environment whose heap entries carry something else than (time, priority, id, event)."""

    def schedule(self, event, priority=NORMAL, delay=0):
        self._queue.append((self._now + delay, priority, event, next(self._eid)))


class SilentSucceed(simpy.Event):
    """An event whose succeed() keeps its outcome under other names."""

    def succeed(self, value=None):
        self.outcome = value
        self.env.schedule(self)
        return self


@pytest.mark.parametrize(
    ("kwargs", "missing"),
    [
        ({"environment": NoEid}, "attribute NoEid._eid"),
        ({"timeout": NoDelay}, "attribute NoDelay._delay"),
        ({"timeout": MoreFields}, "MoreFields also sets _cancelled"),
        ({"environment": OtherEntries}, "heap entry layout (time, priority, id, event)"),
        ({"event": SilentSucceed}, "attribute SilentSucceed._ok"),
    ],
)
def test_the_check_names_what_a_changed_simpy_lacks(kwargs, missing):
    with pytest.raises(fast.SimPyInternalsChanged) as info:
        fast.check_simpy(**kwargs)
    message = str(info.value)
    assert missing in message
    assert "simpy>=4.1,<5" in message
    assert f"installed simpy {version('simpy')}" in message
    assert isinstance(info.value, ImportError)  # so `import minisim...` fails with it


def test_pyproject_pins_the_supported_range():
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert "simpy>=4.1,<5" in deps
    assert fast.SUPPORTED == "simpy>=4.1,<5"
    major, minor = (int(x) for x in version("simpy").split(".")[:2])
    assert (4, 1) <= (major, minor) < (5, 0)


#: SimPy's private names, or the tricks that need them, as they would appear in code.
_PRIVATE = re.compile(
    r"\._now\b|\._queue\b|\._eid\b|\._value\b|\._ok\b|\._delay\b|object\.__new__|heappush"
    r"|\.schedule\("
)
#: Modules that still reach into SimPy themselves, each with why; empty it as they move.
_NOT_YET: dict[str, str] = {}


def test_no_other_module_touches_simpy_internals():
    offenders = {}
    for path in sorted((ROOT / "minisim").rglob("*.py")):
        rel = path.relative_to(ROOT / "minisim").as_posix()
        if rel == "sim/simpy_fast.py":
            continue
        hits = [
            f"{n}: {line.strip()}"
            for n, line in enumerate(path.read_text().splitlines(), 1)
            if _PRIVATE.search(line.split("#")[0])
        ]
        if hits and rel not in _NOT_YET:
            offenders[rel] = hits
        if not hits:
            assert rel not in _NOT_YET, f"{rel} is clean now: drop it from _NOT_YET"
    assert offenders == {}


def test_comes_next_takes_a_wakeup_only_when_it_would_be_the_next_event():
    env = simpy.Environment()
    seen = []

    def probe(_event):
        # inside run_until(env, 100), at t = 10, with a timeout queued for t = 30
        seen.append(("far", fast.comes_next(env, 15), env.now))  # 25 < 30: taken
        seen.append(("tie", fast.comes_next(env, 5), env.now))  # 30, the head's time: not
        seen.append(("end", fast.comes_next(env, 500), env.now))  # past the run's end: not

    fast.call_later(env, 10, probe)
    env.timeout(30)
    fast.run_until(env, 100)
    assert seen == [("far", True, 25), ("tie", False, 25), ("end", False, 25)]
    # Outside a run_until: between slices, and inside SimPy's own env.run.
    assert not fast.comes_next(env, 1) and env.now == 100
    inside = []
    fast.call_later(env, 5, lambda _e: inside.append(fast.comes_next(env, 1)))
    env.run(until=200)
    assert inside == [False]


def test_comes_next_uses_the_event_id_call_later_would():
    a, b = simpy.Environment(), simpy.Environment()
    for env in (a, b):
        env.timeout(50)
    ids = {}

    def later(env, name):
        def go(_e):
            if name == "a":
                fast.call_later(env, 5, lambda _e: None)
            else:
                assert fast.comes_next(env, 5)
            ids[name] = next(env._eid)

        return go

    for env, name in ((a, "a"), (b, "b")):
        fast.call_later(env, 1, later(env, name))
        fast.run_until(env, 10)
    assert ids["a"] == ids["b"]
