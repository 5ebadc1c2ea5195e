"""One run of a scenario: elaborate the worlds, run them, return a :class:`RunResult`.

``shared`` (D-13's default): one robot in one household; the acting learner picks the behaviours
and every learner learns from the same transitions. ``twins``: one robot per learner, each in its
own copy of the household built from the same seed, so all twins meet the same people and the
same perception noise (common random numbers); only what the robots do differs.

The run advances in slices of simulated time so a progress callback can report and a stop request
(Ctrl-C) ends it cleanly at a slice boundary; slicing never changes the results. Nothing here
knows about traces or terminals: subscribers receive the event records (:mod:`minisim.events`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable

import attrs
import numpy as np
import simpy

from minisim import events as ev
from minisim.model.config import HOUR, Scenario, for_seed
from minisim.sim.results import LearnerResult, RobotResult, RunResult
from minisim.sim.robot import Robot
from minisim.sim.simpy_fast import run_until
from minisim.sim.worlds import (
    World,
    after,
    build_world,
    compiles,
    emit_qtables,
    learner_rng,
    make_learner,
    qtable_process,
    start_time_of_day_ms,
)

#: What other modules import from here (the world's elaboration lives in sim/worlds.py).
__all__ = ["SLICE_MS", "Simulation", "learner_rng", "make_learner", "run", "start_time_of_day_ms"]

#: Simulated time advanced between two progress reports / stop checks (at most: a subscriber
#: may ask for less, :meth:`Simulation.run`).
SLICE_MS = HOUR


class Simulation:
    """One run, elaborated: the worlds (one in shared mode, one per learner in twins mode) with
    their SimPy environments, robots and learners, ready to advance.

    ``elaborate -> run -> result``: the constructor builds everything (the bus first hears
    :class:`~minisim.events.RunStarted`), :meth:`run` advances it in slices, :meth:`result`
    collects a :class:`RunResult`. Observers add processes with :meth:`add_process` before
    running.

    ``external=True`` (:mod:`minisim.faces.gym`): one robot, no built-in learner; its decisions are
    made outside SimPy through ``worlds["robot"].external``, which also advances the run in
    place of :meth:`run` (then :meth:`end` closes it).

    Each robot's figures stream into its :class:`~minisim.measure.tally.Tally`, so memory does not
    grow
    with the run; ``warmup_ms`` (default: the scenario's) is where the tally's value starts.
    ``keep_steps=True`` also keeps every step (:class:`~minisim.sim.results.Trajectory`);
    ``hourly=False`` leaves out the per-hour series (the summary's ``hourly``: None), which
    only change what is recorded, never the run.

    ``engine="kernel"``: run each world in the compiled loop (:mod:`minisim.sim.kernel`), the
    same run to the bit, where it can: a run that nobody listens to (no subscribers, no outside
    agent) of a scenario :func:`~minisim.sim.kernel.learning_unsupported` accepts; anything else
    runs on SimPy, as with the default ``"simpy"``. :attr:`engine` says which ran. A compiled
    world has no SimPy environment or robot to add processes to.
    """

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        *,
        mode: str | None = None,
        duration_ms: int | None = None,
        subscribers: Iterable[Callable[[ev.Record], None]] = (),
        external: bool = False,
        warmup_ms: int | None = None,
        keep_steps: bool = False,
        hourly: bool = True,
        engine: str = "simpy",
    ) -> None:
        if engine not in ("simpy", "kernel"):
            raise ValueError(f"engine must be 'simpy' or 'kernel', got {engine!r}")
        if seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed}")
        mode = "shared" if external else mode or scenario.learning.mode
        if mode not in ("shared", "twins"):
            raise ValueError(f"mode must be 'shared' or 'twins', got {mode!r}")
        if duration_ms is not None:
            scenario = attrs.evolve(scenario, duration_ms=duration_ms)
        scenario = for_seed(scenario, seed)  # D-30: the day this seed's household starts
        self.scenario, self.seed, self.mode = scenario, seed, mode
        self.external = external
        self.bus = bus = ev.Bus(subscribers)
        ids = [] if external else [lid for lid, _ in scenario.learning.learners]
        plan: dict[str, tuple[list[str], str | None]]
        if external:
            plan = {"robot": ([], None)}
        elif mode == "shared":
            plan = {"robot": (ids, scenario.learning.acting)}
        else:
            plan = {lid: ([lid], lid) for lid in ids}
        if bus:
            bus.emit(ev.RunStarted(0, scenario.name, seed, mode, tuple(plan), tuple(ids)))
        warmup = scenario.metrics.warmup_ms if warmup_ms is None else warmup_ms
        kernel = engine == "kernel" and not external and not bus and compiles(scenario, plan)

        def elaborate(kernel: bool) -> dict[str, World]:
            return {
                name: build_world(
                    scenario, seed, name, ids, acting, bus, warmup, keep_steps, hourly, kernel
                )
                for name, (ids, acting) in plan.items()
            }

        self._elaborate = elaborate
        #: The engine the worlds run on: ``"kernel"`` (the compiled loop) or ``"simpy"``.
        self.engine = "kernel" if kernel else "simpy"
        self.worlds = elaborate(kernel)
        if bus:
            for world in self.worlds.values():
                world.env.process(
                    qtable_process(world.env, world, scenario.trace.qtable_every_ms, bus)
                )
        self.done_ms = 0
        self.wall_seconds = 0.0
        self.interrupted = False
        self._samplers: list[tuple[int, int, Callable[[str], Callable[[int, float], None]]]] = []

    def run(
        self,
        progress: Callable[[int, int], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> RunResult:
        """Advance to the scenario's end, slice by slice; see :func:`run`."""
        if self.external:
            raise RuntimeError("an external agent's run advances through its ExternalAgent")
        self.advance(self.scenario.duration_ms, progress, should_stop)
        self.finish()
        return self.result()

    def advance(
        self,
        until_ms: int,
        progress: Callable[[int, int], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        """Advance every world to ``until_ms`` (at most the scenario's end), slice by slice,
        without ending the run: a reader may look at the learners between two calls (the
        robustness study's checkpoints). ``run`` is ``advance`` to the end, then ``finish``."""
        if self.external:
            raise RuntimeError("an external agent's run advances through its ExternalAgent")
        total = self.scenario.duration_ms
        until = min(until_ms, total)
        bus = self.bus
        # A subscriber may ask for shorter slices (the trace writer: its flush period, as it
        # takes its records at slice ends); the results do not depend on the slices.
        slice_ms = min([SLICE_MS, *(getattr(s, "slice_ms", SLICE_MS) for s in bus)])
        wall0 = time.perf_counter()
        while self.done_ms < until:
            if should_stop is not None and should_stop():
                self.interrupted = True
                break
            self.done_ms = min(until, self.done_ms + slice_ms)
            self._advance_worlds(self.done_ms)
            bus.slice_ended(self.done_ms)
            if progress is not None:
                progress(self.done_ms, total)
        for world in self.worlds.values():
            if world.kernel is not None:  # the learners as the SimPy path leaves them
                world.kernel.write_back()
        self.wall_seconds += time.perf_counter() - wall0

    def _advance_worlds(self, t_ms: int) -> None:
        if self.engine == "kernel":
            from minisim.sim.kernel import HeapOverflow

            try:
                for world in self.worlds.values():
                    world.kernel.advance(t_ms)  # type: ignore[union-attr]
                return
            except HeapOverflow:  # more events at once than the loop holds: SimPy from 0
                self.engine = "simpy"
                self.worlds = self._elaborate(False)
                samplers, self._samplers = self._samplers, []
                for start, every, make in samplers:
                    self.add_sampler(start, every, make)
                done = 0
                while done < t_ms:  # slices never change the results: any will do
                    done = min(t_ms, done + SLICE_MS)
                    self._advance_worlds(done)
                return
        for world in self.worlds.values():
            run_until(world.env, t_ms)
            if world.lazy_samples:
                world.robot.flush_samples(t_ms)

    def add_sampler(
        self, start_ms: int, every_ms: int, make: Callable[[str], Callable[[int, float], None]]
    ) -> None:
        """Sample every robot's wellbeing every ``every_ms`` from ``start_ms`` (before the run),
        handing ``(t_ms, wellbeing)`` to ``make(name)``'s recorder: a finer sampler for a figure
        (it only reads the drives: the results stay as they were). On either engine."""
        for name, world in self.worlds.items():
            record = make(name)
            if world.kernel is not None:
                world.kernel.add_sampler(start_ms, every_ms, record)
            else:
                robot = world.robot
                world.env.process(after(world.env, start_ms, robot.sampler(every_ms, record)))
        self._samplers.append((start_ms, every_ms, make))

    def add_process(self, make: Callable[[str, simpy.Environment, Robot], object]) -> None:
        """Start an extra SimPy process in every world, before the run: ``make(name, env,
        robot)`` returns its generator. For observers that only read (a finer wellbeing
        sampler): a process that changes nothing leaves the results as they were."""
        if self.engine == "kernel":
            raise RuntimeError("a compiled world has no SimPy process: use engine='simpy'")
        for name, world in self.worlds.items():
            world.env.process(make(name, world.env, world.robot))

    def end(self, interrupted: bool) -> None:
        """End an external agent's run where its clock stands (``interrupted``: before the
        scenario's end) and tell the subscribers (:meth:`finish`)."""
        if not self.external:
            raise RuntimeError("a built-in run ends by itself at the end of run()")
        world = self.worlds["robot"]
        self.done_ms = world.env.now
        self.interrupted = interrupted and self.done_ms < self.scenario.duration_ms
        self.finish()

    def finish(self) -> None:
        """Tell the subscribers the run ended: a last Q-table snapshot and drive state per
        robot, then :class:`~minisim.events.RunEnded` at ``done_ms``."""
        if self.bus:
            for world in self.worlds.values():
                if world.lazy_samples:  # flushed up to done_ms: the drives' sync adds none
                    world.robot.stop_samples()
                emit_qtables(world, self.bus)
                world.robot.emit_drives()
            self.bus.emit(ev.RunEnded(self.done_ms, self.interrupted))

    def result(self) -> RunResult:
        """What the run has produced so far."""
        learners = dict(self.scenario.learning.learners)
        robots = {
            name: RobotResult(
                name,
                world.tally,
                {
                    lid: LearnerResult(
                        kind=learners[lid].kind,
                        q=np.array(learner.q, dtype=float),
                        policy=learner.greedy_policy(),
                        real_updates=learner.real_updates,
                        planning_updates=learner.planning_updates,
                        exploration=learner.exploration,
                    )
                    for lid, learner in world.learners
                },
                world.trajectory,
            )
            for name, world in self.worlds.items()
        }
        return RunResult(
            self.scenario,
            self.seed,
            self.mode,
            self.done_ms,
            self.wall_seconds,
            self.interrupted,
            robots,
        )


def run(
    scenario: Scenario,
    seed: int,
    *,
    mode: str | None = None,
    duration_ms: int | None = None,
    subscribers: Iterable[Callable[[ev.Record], None]] = (),
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
    keep_steps: bool = False,
    engine: str = "simpy",
) -> RunResult:
    """Run ``scenario`` with ``seed``; ``mode``/``duration_ms`` override the scenario's
    (``keep_steps``, ``engine``: see :class:`Simulation`).

    ``progress(done_ms, total_ms)`` is called after each slice; when ``should_stop()`` turns true
    the run ends at the next slice boundary with ``interrupted=True`` (results so far are kept).
    At the end subscribers hear a last Q-table snapshot and drive state per robot, then
    :class:`~minisim.events.RunEnded`.
    """
    sim = Simulation(
        scenario,
        seed,
        mode=mode,
        duration_ms=duration_ms,
        subscribers=subscribers,
        keep_steps=keep_steps,
        engine=engine,
    )
    return sim.run(progress=progress, should_stop=should_stop)
