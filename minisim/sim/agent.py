"""The robot's life (docs/model.md §7-8): reacts to each behaviour's completion.

At every completion it computes the reward (Eq. 9), re-evaluates the dominant motivation and the
perceived next state, lets every learner update from the transition, and has the acting learner
choose the next behaviour. In ``shared`` mode (D-13's default) several learners learn from the
transitions one of them chooses; in ``twins`` mode each robot has one learner that both acts and
learns.

The same life serves an agent outside SimPy (:mod:`minisim.faces.gym`): instead of asking a learner,
it pauses the simulation at each decision point (:class:`ExternalAgent`) and resumes with the
action handed in, so an outside agent lives exactly the steps a built-in learner would.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import simpy

from minisim import events as ev
from minisim.measure.tally import Tally
from minisim.model import drives as eq
from minisim.sim.robot import SUCCESS, Robot
from minisim.sim.simpy_fast import call_later, call_urgent, schedule_succeeded
from minisim.sim.simpy_fast import now as sim_now


class Learner(Protocol):
    """What the robot's life needs of a learner (see :mod:`minisim.learners`)."""

    def select(self, state: int) -> int: ...

    def update(self, s: int, a: int, r: float, s2: int): ...

    def temperature(self, state: int) -> float | None: ...


class RobotLife:
    """One robot's steps (execute, reward, next state, updates, the tally), each run by the
    event that ends the behaviour before it: the wake-up of :meth:`Robot.begin` calls
    :meth:`_ended`, which starts the next behaviour, so a step costs no SimPy process (the
    events, and their order, are those of a process that yields each behaviour's wake-up).

    At each decision point the next behaviour comes from ``select(state)`` or, if ``select`` is
    None, from the event that ``pause(state)`` returns (:class:`ExternalAgent`), whose value is
    the behaviour. The first step waits until a motivation first passes the threshold (D-3).
    """

    def __init__(
        self,
        robot: Robot,
        learners: Sequence[tuple[str, Learner]],
        tally: Tally,
        reward_deficits: str,
        *,
        select: Callable[[int], int] | None = None,
        pause: Callable[[int], simpy.Event] | None = None,
    ) -> None:
        if (select is None) == (pause is None):
            raise ValueError("a robot's life needs either select or pause")
        self.robot, self.env = robot, robot.env
        # Bound once: the learners are of different classes, so ``learner.update`` looked up in
        # every step would miss CPython's per-type lookup cache.
        self._series = [
            (name, learner, learner.update, tally.learner_sink(name)) for name, learner in learners
        ]
        self._record = tally.step
        self._rule = reward_deficits
        self._select, self._pause = select, pause
        self._on_end = self._ended  # one bound method for every wake-up
        self._on_idle = self._idle
        #: The perceived state of the step under way and its behaviour.
        self.state = -1
        self.action = -1

    def start(self) -> None:
        """Begin now: the first look at the motivations comes where a SimPy process started now
        would first run (URGENT, at this instant)."""
        call_urgent(self.env, 0, self._on_idle)

    def _idle(self, _event: object = None) -> None:
        # Robot.wait_for_dominance (D-3): idle, tick by tick, until a motivation has passed the
        # threshold; then the first decision.
        robot = self.robot
        if robot.decide_dominant() is None:
            call_later(self.env, robot.model.tick_ms, self._on_idle)
            return
        self._decide(robot.perceived_state())

    def _decide(self, s: int) -> None:
        self.state = s
        if self._select is not None:
            a = self.action = self._select(s)
            self.robot.begin(a, self._on_end, s)
        else:
            self._pause(s).callbacks.append(self._acted)  # type: ignore[misc]

    def _acted(self, event: simpy.Event) -> None:
        a = self.action = event.value
        self.robot.begin(a, self._on_end)

    def _ended(self, _event: object) -> None:
        robot, bus = self.robot, self.robot.bus
        # One behaviour's end per pass; a failed attempt whose end is the run's very next
        # event is ended in the next pass, without its wake-up (Robot.begin, inline_failure).
        while True:
            s, a = self.state, self.action
            # finish(), then decide_dominant() and perceived_state(), in one
            outcome, duration_ms, before, after, s2 = robot.conclude(self._select is not None)
            r = eq.reward(before, after, s >> 2, duration_ms / 1000, outcome == SUCCESS, self._rule)
            now = sim_now(self.env)  # a C-level read of SimPy's clock (minisim.sim.simpy_fast)
            self._record(now, s, a, outcome, r, duration_ms, s2)
            updates = []
            for name, learner, update, add_q_after in self._series:
                if bus:
                    temperature = learner.temperature(s)
                q_before, q_after, alpha, _, planning_updates = update(s, a, r, s2)
                add_q_after(s, a, q_after)
                if bus:
                    updates.append((name, q_before, q_after, alpha, temperature, planning_updates))
            if bus:
                # The wellbeing now: Eq. 10 of the deficits conclude() just gave
                # (robot.wellbeing()).
                bus.emit(
                    ev.BehaviourEnded(
                        now,
                        robot.name,
                        a,
                        s,
                        s2,
                        outcome,
                        duration_ms,
                        r,
                        tuple(robot.last_motivations),
                        eq.wellbeing(after),
                        tuple(updates),
                    )
                )
            # The next decision (_decide, inlined for the built-in learners).
            self.state = s2
            select = self._select
            if select is None:
                self._pause(s2).callbacks.append(self._acted)  # type: ignore[misc]
                return
            a = self.action = select(s2)
            if robot.begin(a, self._on_end, s2, True) is not None:
                return


def learner_life(
    robot: Robot,
    learners: Sequence[tuple[str, Learner]],
    acting: str,
    tally: Tally,
    reward_deficits: str,
) -> RobotLife:
    """One robot's learning life: the acting learner picks every behaviour (see
    :class:`RobotLife`; :meth:`RobotLife.start` it)."""
    select = dict(learners)[acting].select
    return RobotLife(robot, learners, tally, reward_deficits, select=select)


#: Priority of the events :class:`ExternalAgent` schedules: ahead of SimPy's URGENT (0) and
#: NORMAL (1) events at the same instant (SimPy uses -1 itself to resume a stopped event).
FIRST = -1


class _Now(simpy.Event):
    """An event processed before any other event at its instant (priority :data:`FIRST`)."""

    def fire(self, value: object, delay: int = 0) -> _Now:
        schedule_succeeded(self, value, FIRST, delay)
        return self


class ExternalAgent:
    """The decision points of one robot, handed to code outside SimPy (the Gymnasium env).

    The robot's life (:class:`RobotLife` with ``pause=self.pause``) waits at each decision
    point for the event :meth:`pause` returns; :meth:`act` triggers it with the behaviour and
    steps the simulation to the next decision point or to ``end_ms``. Stepping stops right after
    the event at which the life paused, and the action is processed ahead of every other event
    at its instant, so nothing happens between a decision and the start of its behaviour (as
    with a built-in learner, where they are one Python step). The end is an event ahead of all
    others at ``end_ms``: the run covers ``[0, end_ms)``, as ``env.run(until=end_ms)`` in
    :class:`~minisim.sim.simulation.Simulation`.
    """

    def __init__(self, env: simpy.Environment, end_ms: int) -> None:
        self.env = env
        self.end_ms = end_ms
        #: The perceived state at the current decision point (None before the first one).
        self.state: int | None = None
        self.ended = False
        self._action: _Now | None = None
        self._stop = False
        end = _Now(env)
        end.callbacks.append(self._end)
        end.fire(None, end_ms)

    def _end(self, _event: simpy.Event) -> None:
        self.ended = self._stop = True

    def pause(self, state: int) -> simpy.Event:
        """Called by the robot's life at a decision point: stop stepping, await the action."""
        self.state = state
        self._stop = True
        self._action = action = _Now(self.env)
        return action

    def start(self) -> bool:
        """Run from t = 0 to the first decision point; False if the run ended first."""
        return self._run()

    def act(self, behaviour: int) -> bool:
        """Run ``behaviour`` from this decision point; True at the next one, False at the end."""
        action = self._action
        if self.ended or action is None:
            raise RuntimeError("no decision point is waiting for an action")
        self._action = None
        action.fire(behaviour)
        return self._run()

    def _run(self) -> bool:
        # env.step() rather than env.run(): no StopSimulation to raise and catch at every step.
        self._stop = False
        step = self.env.step
        while not self._stop:
            step()
        return not self.ended
