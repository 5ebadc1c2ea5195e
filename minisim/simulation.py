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
import zlib
from collections.abc import Callable, Iterable
from functools import partial

import attrs
import numpy as np
import simpy

from minisim import events as ev
from minisim import seeding
from minisim.agent import Trajectory, learner_process
from minisim.config import DAY, HOUR, Learner, Scenario
from minisim.household.people import intervals, person_process
from minisim.household.perception import RandomBursts
from minisim.learners import (
    Boltzmann,
    Constant,
    DynaQPlus,
    EpsilonGreedy,
    InverseCount,
    QLambda,
    QLearning,
)
from minisim.robot import Robot
from minisim.spaces import N_ACTIONS, N_STATES

#: Simulated time advanced between two progress reports / stop checks.
SLICE_MS = HOUR


def _key(name: str) -> int:
    """A stable spawn key for a named component (a person, a learner)."""
    return zlib.crc32(name.encode())


def make_learner(cfg: Learner, rng: np.random.Generator):
    """A learner from its configuration (MODEL.md §7)."""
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
        **common,
    )


@attrs.define
class LearnerResult:
    """A learner's final state."""

    kind: str
    q: np.ndarray
    policy: list[int]
    real_updates: int
    planning_updates: int


@attrs.define
class RobotResult:
    """What one robot lived: its trajectory and its learners (one in twins mode)."""

    name: str
    trajectory: Trajectory
    learners: dict[str, LearnerResult]


@attrs.define
class RunResult:
    scenario: Scenario
    seed: int
    mode: str
    sim_ms: int
    wall_seconds: float
    interrupted: bool
    robots: dict[str, RobotResult]


@attrs.define
class _World:
    env: simpy.Environment
    robot: Robot
    trajectory: Trajectory
    learners: list[tuple[str, object]]


def _build_world(
    scenario: Scenario,
    seed: int,
    robot_name: str,
    learner_ids: list[str],
    acting: str,
    bus: ev.Bus,
) -> _World:
    """Elaborate one household and robot; all randomness from the run's seed (one stream each)."""
    root = seeding.root(seed)
    stream = seeding.stream
    env = simpy.Environment()
    robot = Robot(
        env, scenario.model, stream(seeding.child(root, seeding.DURATIONS)), bus, robot_name
    )
    start_tod = scenario.start.hour * 3600 + scenario.start.minute * 60 + scenario.start.second
    start_tod_ms = start_tod * 1000 % DAY
    for person in scenario.people:
        spans = intervals(
            person,
            stream(seeding.child(root, seeding.PEOPLE, _key(person.name))),
            start_tod_ms,
            scenario.duration_ms,
        )
        env.process(person_process(env, spans, partial(robot.on_presence, person.name)))
    for k, (sensor, noise) in enumerate(
        ((robot.user, scenario.perception.user), (robot.music_sensor, scenario.perception.music))
    ):
        sensor.set_noise(
            RandomBursts(
                noise.miss_rate,
                noise.miss_ms,
                stream(seeding.child(root, seeding.PERCEPTION, k, 0)),
            ),
            RandomBursts(
                noise.false_rate,
                noise.false_ms,
                stream(seeding.child(root, seeding.PERCEPTION, k, 1)),
            ),
        )
    configs = dict(scenario.learning.learners)
    learners = [
        (
            lid,
            make_learner(
                configs[lid], seeding.generator(seeding.child(root, seeding.LEARNERS, _key(lid)))
            ),
        )
        for lid in learner_ids
    ]
    trajectory = Trajectory()
    env.process(
        robot.sampler(
            scenario.metrics.sample_ms, trajectory.sample_t_ms, trajectory.sample_wellbeing
        )
    )
    proc = env.process(
        learner_process(robot, learners, acting, trajectory, scenario.model.reward_deficits)
    )
    robot.bind(proc)
    return _World(env, robot, trajectory, learners)


def run(
    scenario: Scenario,
    seed: int,
    *,
    mode: str | None = None,
    duration_ms: int | None = None,
    subscribers: Iterable[Callable[[ev.Record], None]] = (),
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunResult:
    """Run ``scenario`` with ``seed``; ``mode``/``duration_ms`` override the scenario's.

    ``progress(done_ms, total_ms)`` is called after each slice; when ``should_stop()`` turns true
    the run ends at the next slice boundary with ``interrupted=True`` (results so far are kept).
    """
    if seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed}")
    mode = mode or scenario.learning.mode
    total = scenario.duration_ms if duration_ms is None else duration_ms
    if duration_ms is not None:
        scenario = attrs.evolve(scenario, duration_ms=duration_ms)
    bus = ev.Bus(list(subscribers))
    ids = [lid for lid, _ in scenario.learning.learners]
    if mode == "shared":
        worlds = {
            "robot": _build_world(scenario, seed, "robot", ids, scenario.learning.acting, bus)
        }
    elif mode == "twins":
        worlds = {lid: _build_world(scenario, seed, lid, [lid], lid, bus) for lid in ids}
    else:
        raise ValueError(f"mode must be 'shared' or 'twins', got {mode!r}")
    if bus:
        bus.emit(ev.RunStarted(0, scenario.name, seed, mode, tuple(worlds), tuple(ids)))

    wall0 = time.perf_counter()
    done = 0
    interrupted = False
    while done < total:
        if should_stop is not None and should_stop():
            interrupted = True
            break
        done = min(total, done + SLICE_MS)
        for world in worlds.values():
            world.env.run(until=done)
        if progress is not None:
            progress(done, total)
    wall = time.perf_counter() - wall0
    if bus:
        bus.emit(ev.RunEnded(done, interrupted))

    robots = {}
    for name, world in worlds.items():
        robots[name] = RobotResult(
            name,
            world.trajectory,
            {
                lid: LearnerResult(
                    kind=dict(scenario.learning.learners)[lid].kind,
                    q=np.array(learner.q, dtype=float),
                    policy=learner.greedy_policy(),
                    real_updates=learner.real_updates,
                    planning_updates=learner.planning_updates,
                )
                for lid, learner in world.learners
            },
        )
    return RunResult(scenario, seed, mode, done, wall, interrupted, robots)
