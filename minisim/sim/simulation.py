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
from minisim.learners import (
    Boltzmann,
    Constant,
    DynaQPlus,
    EpsilonGreedy,
    InverseCount,
    QLambda,
    QLearning,
)
from minisim.measure.hourly import HourlySeries
from minisim.measure.tally import Tally
from minisim.model.config import HOUR, Learner, Model, Scenario, for_seed
from minisim.model.spaces import N_ACTIONS, N_STATES
from minisim.rng import Streams
from minisim.sim.agent import ExternalAgent, RobotLife, learner_life
from minisim.sim.people import build_household
from minisim.sim.results import LearnerResult, RobotResult, RunResult, Trajectory
from minisim.sim.robot import Robot
from minisim.sim.simpy_fast import run_until
from minisim.units import time_of_day_ms

#: Simulated time advanced between two progress reports / stop checks (at most: a subscriber
#: may ask for less, :meth:`Simulation.run`).
SLICE_MS = HOUR


def learner_rng(seed: int, lid: str) -> np.random.Generator:
    """The random stream learner ``lid`` gets in a run with ``seed`` (its own spawn key)."""
    return Streams(seed).learner(lid)


def make_learner(cfg: Learner, rng: np.random.Generator, model: Model | None = None):
    """A learner from its configuration (docs/model.md §7); ``kind = "fixed"``: an agent acting by
    its policy (a named one is resolved against ``model``, the default model if None);
    ``kind = "random"``: an agent acting at random from ``rng`` (D-22)."""
    if cfg.kind == "fixed":
        from minisim.model import policies

        return policies.FixedPolicy(policies.resolve(cfg.policy, model or Model()))
    if cfg.kind == "random":
        from minisim.model import policies

        return policies.RandomAgent(rng)
    x = cfg.exploration
    exploration = (
        Boltzmann(t0=x.t0, dr=x.dr, t_min=x.t_min)
        if x.kind == "boltzmann"
        else EpsilonGreedy(x.epsilon)
    )
    common = dict(
        gamma=cfg.gamma,
        step_size=InverseCount() if cfg.alpha is None else Constant(cfg.alpha),
        exploration=exploration,
        rng=rng,
        q_init=cfg.q_init,
    )
    if cfg.kind == "q_learning":
        return QLearning(N_STATES, N_ACTIONS, **common)
    if cfg.kind == "q_lambda":
        return QLambda(N_STATES, N_ACTIONS, lam=cfg.lam, **common)
    return DynaQPlus(
        N_STATES,
        N_ACTIONS,
        lam=cfg.lam,
        planning_steps=cfg.planning_steps,
        min_samples=cfg.min_samples,
        kappa=cfg.kappa,
        count_planning=cfg.count_planning,
        planning_choice=cfg.planning_choice,  # D-17
        **common,
    )


@attrs.define
class _World:
    env: simpy.Environment
    robot: Robot
    tally: Tally
    learners: list[tuple[str, object]]
    external: ExternalAgent | None = None
    lazy_samples: bool = False  # Robot.sample_lazily: flush them at the end of each slice
    #: The world in the compiled loop (``engine="kernel"``): then no env and no robot.
    kernel: object | None = None

    @property
    def trajectory(self) -> Trajectory | None:
        """Every step, if the simulation keeps them (``keep_steps``)."""
        return self.tally.steps


def start_time_of_day_ms(scenario: Scenario) -> int:
    """The time of day at t = 0, in ms after midnight."""
    return time_of_day_ms(scenario.start)


def _build_world(
    scenario: Scenario,
    seed: int,
    robot_name: str,
    learner_ids: list[str],
    acting: str | None,
    bus: ev.Bus,
    warmup_ms: int,
    keep_steps: bool,
    hourly: bool = True,
    kernel: bool = False,
) -> _World:
    """Elaborate one household and robot; all randomness from the run's seed (one stream each).

    ``acting`` None: the decisions are made outside SimPy, through the world's ``external``.
    ``kernel``: the household, the robot and its life in the compiled loop
    (:mod:`minisim.sim.kernel.learning`), with the same learners and tally.
    """
    streams = Streams(seed)
    configs = dict(scenario.learning.learners)
    if kernel:
        from minisim.sim.kernel.learning import LearningWorld

        learners, tally = _learners_and_tally(
            scenario, streams, learner_ids, configs, warmup_ms, keep_steps, hourly
        )
        assert acting is not None
        world = LearningWorld(scenario, seed, learners, acting, tally, warmup_ms)
        return _World(None, None, tally, learners, kernel=world)  # type: ignore[arg-type]
    env = simpy.Environment()
    robot = Robot(env, scenario.model, streams.durations(), bus, robot_name)
    build_household(env, scenario, streams, robot)
    learners, tally = _learners_and_tally(
        scenario, streams, learner_ids, configs, warmup_ms, keep_steps, hourly
    )
    # The wellbeing samples: a sampler process where someone may look while the run goes (a
    # subscriber takes each Sample record; an external agent reads the tally at its decision
    # points), else computed when the clock next moves (the same samples, without their
    # events). The trace writer ignores samples: a traced run computes them lazily too.
    metrics = scenario.metrics
    lazy = not bus.wants(ev.Sample) and acting is not None and scenario.model.integrator == "exact"
    if lazy:
        robot.sample_lazily(metrics.sample_ms, tally.sample)
    else:
        env.process(robot.sampler(metrics.sample_ms, tally.sample))
    rule = scenario.model.reward_deficits
    external = None
    if acting is None:
        external = ExternalAgent(env, scenario.duration_ms)
        life = RobotLife(robot, learners, tally, rule, pause=external.pause)
    else:
        life = learner_life(robot, learners, acting, tally, rule)
    life.start()
    return _World(env, robot, tally, learners, external, lazy)


def _learners_and_tally(
    scenario: Scenario,
    streams: Streams,
    learner_ids: list[str],
    configs: dict[str, Learner],
    warmup_ms: int,
    keep_steps: bool,
    hourly: bool,
) -> tuple[list[tuple[str, object]], Tally]:
    """A world's learners, each from its own stream, and the tally of its robot."""
    learners = [
        (lid, make_learner(configs[lid], streams.learner(lid), scenario.model))
        for lid in learner_ids
    ]
    # Every learner has its series from the start: a run stopped before its first step still
    # summarizes (an empty series, not a missing one).
    metrics = scenario.metrics
    tally = Tally(
        [lid for lid, _ in learners],
        window_ms=metrics.window_ms,
        warmup_ms=warmup_ms,
        sample_ms=metrics.sample_ms,
        steps=Trajectory(q_after={lid: [] for lid, _ in learners}) if keep_steps else None,
    )
    if hourly:  # the summary's per-hour series: a tenth of a run's time, for those who read it
        tally.hourly = HourlySeries(
            {lid: getattr(lr.exploration, "temperature", None) for lid, lr in learners}
        )
    return learners, tally


def _qtable_process(env: simpy.Environment, world: _World, every_ms: int, bus: ev.Bus):
    """SimPy process: snapshot every learner's Q table at the start and every ``every_ms``
    (only when someone listens; it reads the learners and changes nothing, so results do not
    depend on it). The snapshot at t = 0 gives a viewer's Q-table panel a table at the start."""
    _emit_qtables(world, bus)
    while True:
        yield env.timeout(every_ms)
        _emit_qtables(world, bus)


def _emit_qtables(world: _World, bus: ev.Bus) -> None:
    now = world.env.now
    for lid, learner in world.learners:
        bus.emit(ev.QTable(now, world.robot.name, lid, learner.q_rows()))


def _compiles(scenario: Scenario, plan: dict[str, tuple[list[str], str | None]]) -> bool:
    """Whether the compiled loop runs every world of ``plan``."""
    from minisim.sim.kernel import learning_unsupported

    configs = dict(scenario.learning.learners)
    return all(
        learning_unsupported(scenario, [(lid, configs[lid]) for lid in ids]) is None
        for ids, _ in plan.values()
    )


def _after(env: simpy.Environment, delay_ms: int, process):
    """SimPy process: ``process``, started ``delay_ms`` from now."""
    yield env.timeout(delay_ms)
    yield from process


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
        kernel = engine == "kernel" and not external and not bus and _compiles(scenario, plan)

        def elaborate(kernel: bool) -> dict[str, _World]:
            return {
                name: _build_world(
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
                    _qtable_process(world.env, world, scenario.trace.qtable_every_ms, bus)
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
                    world.kernel.advance(t_ms)  # type: ignore[attr-defined]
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
                world.kernel.add_sampler(start_ms, every_ms, record)  # type: ignore[attr-defined]
            else:
                robot = world.robot
                world.env.process(_after(world.env, start_ms, robot.sampler(every_ms, record)))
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
                _emit_qtables(world, self.bus)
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
