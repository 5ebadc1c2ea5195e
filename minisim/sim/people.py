"""The household around a robot: the people's comings and goings as SimPy processes, along
the presence intervals that :mod:`minisim.household.people` draws, and the sensors' noise.
:func:`build_household` is the one place a household is built, for every run (a learner's, a
fixed policy's, the Gymnasium environment's)."""

from __future__ import annotations

from collections.abc import Callable, Generator, Iterator
from functools import partial
from typing import TYPE_CHECKING

import simpy

from minisim.household.people import intervals
from minisim.model.config import Scenario
from minisim.rng import Streams
from minisim.sim.perception import NEVER, RandomBursts, WindowedBursts
from minisim.sim.simpy_fast import Wakeup, call_later, now
from minisim.units import time_of_day_ms

if TYPE_CHECKING:
    from minisim.sim.robot import Robot


def build_household(
    env: simpy.Environment, scenario: Scenario, streams: Streams, robot: Robot
) -> None:
    """Start ``scenario``'s people in ``env`` (each from its own stream) and give ``robot``'s
    user and music sensors their missed and false detections (each from its own stream)."""
    for person in scenario.people:
        spans = intervals(person, streams.person(person.name), scenario.start, scenario.duration_ms)
        on_change = partial(robot.on_presence, person.name)
        if person.perception is not None:  # D-28: the detector misses this person on its own
            rate, mean_ms = person.perception
            misses = RandomBursts(rate, mean_ms, streams.person_misses(person.name))
            on_change = PersonalMisses(env, robot, person.name, misses).on_presence
        env.process(person_process(env, spans, on_change))
    tod = time_of_day_ms(scenario.start)
    for sensor, noise, name in (
        (robot.user, scenario.perception.user, "user"),
        (robot.music_sensor, scenario.perception.music, "music"),
    ):
        miss, false = streams.perception(name, "miss"), streams.perception(name, "false")
        if noise.by_time:  # D-27: values by the time of day
            w = noise.by_time
            sensor.set_noise(
                WindowedBursts(
                    noise.miss_rate,
                    noise.miss_ms,
                    [(x.start_ms, x.end_ms, x.miss_rate, x.miss_ms) for x in w],
                    tod,
                    miss,
                ),
                WindowedBursts(
                    noise.false_rate,
                    noise.false_ms,
                    [(x.start_ms, x.end_ms, x.false_rate, x.false_ms) for x in w],
                    tod,
                    false,
                ),
            )
        else:
            sensor.set_noise(
                RandomBursts(noise.miss_rate, noise.miss_ms, miss),
                RandomBursts(noise.false_rate, noise.false_ms, false),
            )


class PersonalMisses:
    """One person's own missed detections (D-28): while they are present the detector sees them
    outside their miss bursts only, and the robot hears when that changes (``on_seen``).
    The truth (``on_presence``) is the person's, whatever the detector sees."""

    __slots__ = ("env", "robot", "name", "misses", "present", "seen", "_timer")

    def __init__(self, env: simpy.Environment, robot: Robot, name: str, misses: RandomBursts):
        self.env, self.robot, self.name, self.misses = env, robot, name, misses
        self.present = self.seen = False
        self._timer: Wakeup | None = None
        robot.tracked.add(name)

    def on_presence(self, present: bool) -> None:
        self.present = present
        if not present and self.seen:
            self.seen = False
            self.robot.on_seen(False)
        self.robot.on_presence(self.name, present)
        if self._timer is not None:
            self._timer.callbacks.clear()  # a wake-up planned while present: let it pass
            self._timer = None
        if present:
            self._refresh()

    def _refresh(self, _event: Wakeup | None = None) -> None:
        if _event is not None and _event is not self._timer:
            return
        t = now(self.env)
        seen = not self.misses.active(t)
        nxt = self.misses.next_change(t)
        self._timer = None if nxt == NEVER else call_later(self.env, nxt - t, self._refresh)
        if seen != self.seen:
            self.seen = seen
            self.robot.on_seen(seen)


def person_process(
    env: simpy.Environment,
    spans: Iterator[tuple[int, int]],
    on_change: Callable[[bool], None],
) -> Generator[simpy.Event, object, None]:
    """SimPy process: arrive and leave along ``spans`` (``on_change(True)`` on arrival)."""
    for arrive, leave in spans:
        if arrive > env.now:
            yield env.timeout(arrive - env.now)
        on_change(True)
        yield env.timeout(leave - env.now)
        on_change(False)
