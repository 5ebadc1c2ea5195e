"""What the robot's drives mean to it: deficits (docs/model.md §2), wellbeing (Eq. 10),
motivations (Eq. 7), the dominant one (D-3) and the state the learner perceives (§IV-B).

:class:`Motivation` is the part of :class:`minisim.sim.robot.Robot` that reads its drive clock
and decides; the robot's body (rates, the household's hooks, behaviours) is the rest. It is a base
class rather than an object of its own because these readers run at every decision and the body
reads their per-tick cache (:meth:`Motivation._synced_deficits`) directly: one instance, no
indirection on the hot path. The equations are :mod:`minisim.model.drives`'s, some inlined here
with the same operations in the same order (``tests/test_robot.py`` checks them against it).
"""

from __future__ import annotations

import simpy

from minisim.model import drives as eq
from minisim.model.config import Model
from minisim.model.spaces import STIMULI, encode_state
from minisim.sim.clock import ExactClock
from minisim.sim.perception import Sensor
from minisim.sim.simpy_fast import now

_F = eq.FIXED


class Motivation:
    """Deficits, motivations and the dominant motivation of a robot, read off ``self.clock``.

    The robot sets ``env``, ``clock``, ``user`` and ``music_sensor``; variables 0-3 of the clock
    are the drives, 4-5 the user and music stimulus intensities.
    """

    env: simpy.Environment
    clock: ExactClock
    user: Sensor
    music_sensor: Sensor

    def __init__(self, model: Model) -> None:
        self._ideals = [d.ideal for d in model.drives]
        self._boosts = [tuple(STIMULI.index(k) for k in d.stimuli) for d in model.drives]
        self._stimulus_scale = scale = model.stimulus_scale
        # Per motivation some stimulus boosts, (its index, the stimuli, N_i * scale): Eq. 7's
        # divisor precomputed (the same product, the same bits); the others are their deficits.
        self._boosted = [(i, ks, len(ks) * scale) for i, ks in enumerate(self._boosts) if ks]
        # The same, by how many stimuli boost it (a decision adds one or two without a loop).
        self._boosted_by_one = [(i, ks[0], n) for i, ks, n in self._boosted if len(ks) == 1]
        self._boosted_by_two = [(i, *ks, n) for i, ks, n in self._boosted if len(ks) == 2]
        self._boosted_by_more = [(i, ks, n) for i, ks, n in self._boosted if len(ks) > 2]
        self._dominance = model.dominance
        self._threshold_rule = model.dominance == "threshold"  # D-3
        self._threshold = model.dominance_threshold
        self.dominant_motivation: int | None = None
        self.last_motivations: list[float] = []  # as of the last decide_dominant()
        self._deficits: tuple[float, ...] = ()
        self._deficits_tick = -1

    def deficits(self) -> tuple[float, ...]:
        """The four deficits now (cached per tick: several readers ask at each decision)."""
        self.clock.sync()
        return self._synced_deficits()

    def _synced_deficits(self) -> tuple[float, ...]:
        # The clock is already at now (the caller synced it at this instant). A tuple, so that
        # Outcome can hold it as it is.
        clock = self.clock
        if clock.tick != self._deficits_tick:
            v, ideals = clock.values, self._ideals
            self._deficits = (
                abs(v[0] / _F - ideals[0]),
                abs(v[1] / _F - ideals[1]),
                abs(v[2] / _F - ideals[2]),
                abs(v[3] / _F - ideals[3]),
            )
            self._deficits_tick = clock.tick
        return self._deficits

    def wellbeing(self) -> float:
        return eq.wellbeing(self.deficits())

    def motivations(self) -> list[float]:
        """Eq. 7 (:func:`minisim.model.drives.motivations`) on the deficits and stimuli now."""
        self.clock.sync()
        return self._synced_motivations()

    def _synced_motivations(self) -> list[float]:
        # The clock is already at now.
        clock = self.clock
        d = self._deficits if clock.tick == self._deficits_tick else self._synced_deficits()
        v = clock.values
        return eq.motivations(d, (v[4] / _F, v[5] / _F), self._boosts, self._stimulus_scale)

    def decide_dominant(self) -> int | None:
        """Re-evaluate the dominant motivation now (D-3) and remember it.

        It is evaluated where the robot perceives its state: at every decision point, and on
        every tick while it idles before any motivation has passed the threshold. "The last one"
        of D-3 is therefore the dominant motivation of the previous decision.
        """
        self.clock.sync()
        return self._decide_synced()

    def _decide_synced(self) -> int | None:
        # decide_dominant() with the clock already at now: _synced_motivations() with its loop
        # unrolled (each boosted motivation is drives.motivation of its stimuli's sum), and
        # D-3's threshold rule (drives.dominant) for the four motivations, the other rules
        # asked of it.
        clock = self.clock
        d = self._deficits if clock.tick == self._deficits_tick else self._synced_deficits()
        v = clock.values
        m = self.last_motivations = list(d)
        if v[4] or v[5]:  # no stimulus: every motivation is its deficit (d + d * 0.0 / N is d)
            stimuli = (v[4] / _F, v[5] / _F)
            boost = eq.motivation
            # The sum of one or two stimuli (0.0 + s, then + s': the bits of the loop's sum).
            for i, k, divisor in self._boosted_by_one:
                m[i] = boost(d[i], stimuli[k], divisor)
            for i, k, k2, divisor in self._boosted_by_two:
                m[i] = boost(d[i], stimuli[k] + stimuli[k2], divisor)
            for i, ks, divisor in self._boosted_by_more:
                total = 0.0
                for k in ks:
                    total += stimuli[k]
                m[i] = boost(d[i], total, divisor)
        if self._threshold_rule:
            m0, m1, m2, m3 = m
            best, value = 0, m0
            if m1 > value:
                best, value = 1, m1
            if m2 > value:
                best, value = 2, m2
            if m3 > value:
                best, value = 3, m3
            if value > self._threshold:
                self.dominant_motivation = best
            return self.dominant_motivation
        self.dominant_motivation = self._dominant(m)
        return self.dominant_motivation

    def decide_state(self) -> int:
        """:meth:`decide_dominant` then :meth:`perceived_state`, at a decision point after the
        first (a dominant motivation exists)."""
        if self.clock.now_ms != now(self.env):
            self.clock.sync()
        dominant = self._decide_synced()
        assert dominant is not None
        return (
            dominant * 4
            + (2 if self.user.perceived else 0)
            + (1 if self.music_sensor.perceived else 0)
        )

    def _dominant(self, motivations: list[float]) -> int | None:
        return eq.dominant(motivations, self._threshold, self.dominant_motivation, self._dominance)

    def perceived_state(self) -> int:
        """The learner's state (§IV-B): the dominant motivation and what is perceived."""
        assert self.dominant_motivation is not None
        return encode_state(
            self.dominant_motivation, self.user.perceived, self.music_sensor.perceived
        )

    def peek_state(self) -> int:
        """The state the robot would perceive now if it decided, without deciding (nothing is
        remembered: the next decision sees the same D-3 history)."""
        dominant = self._dominant(self.motivations())
        return encode_state(dominant, self.user.perceived, self.music_sensor.perceived)
