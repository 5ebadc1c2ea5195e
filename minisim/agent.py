"""The learner process (MODEL.md §7-8): reacts to each behaviour's completion.

At every completion it computes the reward (Eq. 9), re-evaluates the dominant motivation and the
perceived next state, lets every learner update from the transition, and has the acting learner
choose the next behaviour. In ``shared`` mode (D-13's default) several learners learn from the
transitions one of them chooses; in ``twins`` mode each robot has one learner that both acts and
learns.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import attrs

from minisim import drives as eq
from minisim import events as ev
from minisim.robot import SUCCESS, Robot


class Learner(Protocol):
    """What the learner process needs of a learner (see :mod:`minisim.learners`)."""

    def select(self, state: int) -> int: ...

    def update(self, s: int, a: int, r: float, s2: int): ...

    def temperature(self, state: int) -> float | None: ...


@attrs.define
class Trajectory:
    """One robot's real steps, one entry per executed behaviour (column lists, cheap to append).

    ``t_ms`` is the step's end; ``q_after[learner]`` holds Q(state, action) after that learner's
    update of the step (the series convergence metrics need, D-14).
    """

    t_ms: list[int] = attrs.field(factory=list)
    state: list[int] = attrs.field(factory=list)
    action: list[int] = attrs.field(factory=list)
    outcome: list[str] = attrs.field(factory=list)
    reward: list[float] = attrs.field(factory=list)
    duration_ms: list[int] = attrs.field(factory=list)
    next_state: list[int] = attrs.field(factory=list)
    q_after: dict[str, list[float]] = attrs.field(factory=dict)
    sample_t_ms: list[int] = attrs.field(factory=list)
    sample_wellbeing: list[float] = attrs.field(factory=list)

    def __len__(self) -> int:
        return len(self.t_ms)


def learner_process(
    robot: Robot,
    learners: Sequence[tuple[str, Learner]],
    acting: str,
    trajectory: Trajectory,
    reward_deficits: str,
):
    """SimPy process of one robot's learning life (bind it to the robot: it runs the behaviours).

    The first step waits until a motivation first passes the threshold (D-3).
    """
    bus = robot.bus
    actor = dict(learners)[acting]
    for name, _ in learners:
        trajectory.q_after.setdefault(name, [])
    series = [(name, learner, trajectory.q_after[name]) for name, learner in learners]
    yield from robot.wait_for_dominance()
    s = robot.perceived_state()
    while True:
        a = actor.select(s)
        out = yield from robot.execute(a)
        robot.decide_dominant()
        s2 = robot.perceived_state()
        ok = out.outcome == SUCCESS
        r = eq.reward(out.before, out.after, s >> 2, out.duration_ms / 1000, ok, reward_deficits)
        now = robot.env.now
        trajectory.t_ms.append(now)
        trajectory.state.append(s)
        trajectory.action.append(a)
        trajectory.outcome.append(out.outcome)
        trajectory.reward.append(r)
        trajectory.duration_ms.append(out.duration_ms)
        trajectory.next_state.append(s2)
        for name, learner, q_after in series:
            if bus:
                temperature = learner.temperature(s)
            u = learner.update(s, a, r, s2)
            q_after.append(u.q_after)
            if bus:
                bus.emit(
                    ev.LearnerStep(
                        now,
                        robot.name,
                        name,
                        s,
                        a,
                        r,
                        s2,
                        u.q_before,
                        u.q_after,
                        u.alpha,
                        temperature,
                        u.planning_updates,
                    )
                )
        if bus:
            bus.emit(ev.BehaviourEnded(now, robot.name, a, s, s2, out.outcome, out.duration_ms, r))
            bus.emit(
                ev.Decision(
                    now, robot.name, tuple(robot.last_motivations), s2 >> 2, s2, robot.wellbeing()
                )
            )
        s = s2
