"""Elaborating one world of a run: its household, robot, learners and tally, on SimPy or in
the compiled loop, and the processes that only watch it (Q-table snapshots, extra samplers).

:class:`~minisim.sim.simulation.Simulation` builds its worlds here (one in shared mode, one per
learner in twins mode) and advances them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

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
from minisim.model.config import Learner, Model, Scenario
from minisim.model.spaces import N_ACTIONS, N_STATES
from minisim.rng import Streams
from minisim.sim.agent import ExternalAgent, RobotLife, learner_life
from minisim.sim.people import build_household
from minisim.sim.results import Trajectory
from minisim.sim.robot import Robot
from minisim.units import time_of_day_ms

if TYPE_CHECKING:  # numba is loaded only where the loop runs
    from minisim.learners.base import TabularLearner
    from minisim.model.policies import FixedPolicy, RandomAgent
    from minisim.sim.kernel.learning import LearningWorld


def learner_rng(seed: int, lid: str) -> np.random.Generator:
    """The random stream learner ``lid`` gets in a run with ``seed`` (its own spawn key)."""
    return Streams(seed).learner(lid)


def make_learner(
    cfg: Learner, rng: np.random.Generator, model: Model | None = None
) -> TabularLearner | FixedPolicy | RandomAgent:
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
class World:
    env: simpy.Environment
    robot: Robot
    tally: Tally
    learners: list[tuple[str, object]]
    external: ExternalAgent | None = None
    lazy_samples: bool = False  # Robot.sample_lazily: flush them at the end of each slice
    #: The world in the compiled loop (``engine="kernel"``): then no env and no robot.
    kernel: LearningWorld | None = None

    @property
    def trajectory(self) -> Trajectory | None:
        """Every step, if the simulation keeps them (``keep_steps``)."""
        return self.tally.steps


def start_time_of_day_ms(scenario: Scenario) -> int:
    """The time of day at t = 0, in ms after midnight."""
    return time_of_day_ms(scenario.start)


def build_world(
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
) -> World:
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
        return World(None, None, tally, learners, kernel=world)  # type: ignore[arg-type]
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
    return World(env, robot, tally, learners, external, lazy)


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


def qtable_process(env: simpy.Environment, world: World, every_ms: int, bus: ev.Bus):
    """SimPy process: snapshot every learner's Q table at the start and every ``every_ms``
    (only when someone listens; it reads the learners and changes nothing, so results do not
    depend on it). The snapshot at t = 0 gives a viewer's Q-table panel a table at the start."""
    emit_qtables(world, bus)
    while True:
        yield env.timeout(every_ms)
        emit_qtables(world, bus)


def emit_qtables(world: World, bus: ev.Bus) -> None:
    now = world.env.now
    for lid, learner in world.learners:
        bus.emit(ev.QTable(now, world.robot.name, lid, learner.q_rows()))


def compiles(scenario: Scenario, plan: dict[str, tuple[list[str], str | None]]) -> bool:
    """Whether the compiled loop runs every world of ``plan``."""
    from minisim.sim.kernel import learning_unsupported

    configs = dict(scenario.learning.learners)
    return all(
        learning_unsupported(scenario, [(lid, configs[lid]) for lid in ids]) is None
        for ids, _ in plan.values()
    )


def after(env: simpy.Environment, delay_ms: int, process):
    """SimPy process: ``process``, started ``delay_ms`` from now."""
    yield env.timeout(delay_ms)
    yield from process
