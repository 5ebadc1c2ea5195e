"""The robot's body: its drive clock, what it perceives, and behaviour execution (SimPy).

The robot knows nothing of learning: :meth:`Robot.execute` runs one behaviour to its end and
returns how it went; the learner process (:mod:`minisim.sim.agent`) decides what to run next. The
household (people, sensors, the music player) calls the robot's ``on_*`` hooks; each hook brings
the clock up to now before changing a rate (the order at an instant is documented in
:mod:`minisim.sim.clock`). What the drives mean to the robot (deficits, motivations, the dominant
one, the perceived state) is its base class's, :class:`minisim.sim.motivation.Motivation`; its
wellbeing samples are :mod:`minisim.sim.samples`'.
"""

from __future__ import annotations

from collections.abc import Callable, Generator
from functools import partial
from math import exp
from typing import NamedTuple

import simpy

from minisim import events as ev
from minisim.events import FAILED, LOST, SUCCESS
from minisim.model import drives as eq
from minisim.model.config import Model
from minisim.model.distributions import LogNormal, Uniform
from minisim.model.spaces import BEHAVIOURS, STIMULI
from minisim.rng import Stream
from minisim.sim import samples
from minisim.sim.clock import NEVER, ExactClock, TickClock, make_clock
from minisim.sim.motivation import Motivation
from minisim.sim.music import MusicPlayer
from minisim.sim.perception import Sensor
from minisim.sim.simpy_fast import Wakeup, call_later, comes_next, now, redirect

TURN_ON_MUSIC = BEHAVIOURS.index("turn_on_music")
USER, MUSIC = STIMULI.index("user"), STIMULI.index("music")
_F = eq.FIXED
_tuple_new = tuple.__new__


def _sampler(distribution: object, stream: Stream) -> Callable[[], int]:
    """``lambda: distribution.sample(stream)``, for the distributions of the defaults with
    their arithmetic (:mod:`minisim.model.distributions`) inlined: one call per draw, not three."""
    if isinstance(distribution, LogNormal):
        median, sigma, normal = distribution.median_ms, distribution.sigma, stream.normal
        return lambda: max(1, round(median * exp(sigma * normal())))
    if isinstance(distribution, Uniform):
        low, span, uniform = (
            distribution.low_ms,
            distribution.high_ms - distribution.low_ms,
            stream.uniform,
        )
        return lambda: max(1, round(low + span * uniform()))
    return partial(distribution.sample, stream)  # type: ignore[attr-defined]


class Outcome(NamedTuple):
    """How one execution went (D-6); ``before``/``after``: the four deficits at start and end.

    A NamedTuple rather than an attrs record: one is made per behaviour, on the hot path.
    """

    behaviour: int
    outcome: str
    start_ms: int
    duration_ms: int
    before: tuple[float, ...]
    after: tuple[float, ...]


class Robot(Motivation):
    """One robot living in one household.

    Variables 0-3 of the clock are the drives, 4-5 the user and music stimulus intensities.
    """

    def __init__(
        self,
        env: simpy.Environment,
        model: Model,
        durations: Stream,
        bus: ev.Bus,
        name: str = "robot",
    ) -> None:
        self.env = env
        self.model = model
        self.name = name
        self.bus = bus
        self._durations = durations
        # D-16, D-18: Table 1's drift per tick, or per ``drift_per`` applied in tick steps.
        drift = [d.drift * model.drift_scale for d in model.drives]
        # Per-tick drive rates in fixed point: idle (drift alone) and per behaviour (D-4).
        self._idle_rates = [eq.to_fixed(x) for x in drift]
        self._behaviour_rates = [
            [eq.to_fixed(x) for x in eq.net_rates(drift, b.effects, model.effects)]
            for b in model.behaviours
        ]
        self._gain = [eq.to_fixed(s.gain) for s in model.stimuli]
        self._decay = [-eq.to_fixed(s.decay) for s in model.stimuli]
        # Ideals, Eq. 7's boosts, D-3's rule; the dominant motivation and the deficits' cache.
        Motivation.__init__(self, model)
        self._samplers = [_sampler(b.duration, durations) for b in model.behaviours]
        self._needs = [(("user" in b.needs), ("music" in b.needs)) for b in model.behaviours]
        self._needy = [u or m for u, m in self._needs]  # needs something: can be lost (D-6)
        self._need_truth = model.need_rule == "present_and_perceived"
        self._hold = model.track_hold_ms  # D-19
        self._duration_scale = model.duration_scale  # D-20
        # D-19: when each sensor (USER, MUSIC) last stopped perceiving and last perceived again.
        self._lost_at = [-1, -1]
        self._back_at = [-1, -1]
        self._execution = 0  # counts executions, so a hold's deferred check finds its own

        values = [d.initial for d in model.drives] + [0.0, 0.0]
        lo = [d.low for d in model.drives] + [s.low for s in model.stimuli]
        hi = [d.high for d in model.drives] + [s.high for s in model.stimuli]
        self.clock: ExactClock = make_clock(
            model.integrator,
            env,
            model.tick_ms,
            [eq.to_fixed(x) for x in values],
            [eq.to_fixed(x) for x in lo],
            [eq.to_fixed(x) for x in hi],
        )
        self.clock.rates[:4] = self._idle_rates
        self.clock.rates[4:] = [self._decay[USER], self._decay[MUSIC]]

        self.present = 0  # people truly with the robot
        #: those of them the person detector could see now (D-28: a person the detector is
        #: missing counts as absent for it); ``present`` unless some person has own misses
        self.seen = 0
        self.tracked: set[str] = set()  # people whose own misses keep ``seen`` (D-28)
        self.user = Sensor(env, "user", partial(self._set_stimulus, USER))
        self.music_sensor = Sensor(env, "music", partial(self._set_stimulus, MUSIC))
        self.music = MusicPlayer(env, model.music_on_ms, model.music_restart, self._on_music)
        self.running: int | None = None  # behaviour whose effects are applied
        # The behaviour begin() started: its wake-up, what it is, when, the deficits then.
        self._waiting: Wakeup | None = None
        self._behaviour = -1
        self._feasible = False
        self._start_ms = 0
        self._before: tuple[float, ...] = ()
        self._losing = False
        # conclude(then_begin=True) left the idle rates for begin() to report (see there).
        self._unreported = False
        self._lazy_samples: samples.LazySamples | None = None  # sample_lazily()
        if bus:
            self.emit_drives()  # the starting point of every drive's piecewise-linear path

    # ----------------------------------------------------------------- reading the body
    def values(self) -> list[float]:
        """Drives and stimuli now (drive units)."""
        self.clock.sync()
        return [x / _F for x in self.clock.values]

    def needs_met(self, behaviour: int) -> bool:
        """D-6: the user (the music) must be perceived, and truly there unless ``need_rule`` says
        ``perceived``."""
        need_user, need_music = self._needs[behaviour]
        if need_user and not (self.user.perceived and (self.present > 0 or not self._need_truth)):
            return False
        return not (
            need_music
            and not (self.music_sensor.perceived and (self.music.on or not self._need_truth))
        )

    # ----------------------------------------------------------------- hooks of the household
    def on_presence(self, person: str, present: bool) -> None:
        self.present += 1 if present else -1
        if person not in self.tracked:
            self.seen += 1 if present else -1
        if self.bus:
            self.bus.emit(ev.Presence(now(self.env), self.name, person, present, self.present))
        self.user.set_truth(self.seen > 0)
        if self.running is not None:
            self._check_needs()

    def on_seen(self, seen: bool) -> None:
        """A present person with misses of their own (D-28) comes into, or out of, the
        detector's sight."""
        self.seen += 1 if seen else -1
        self.user.set_truth(self.seen > 0)
        if self.running is not None:
            self._check_needs()

    def _on_music(self, on: bool) -> None:
        if self.bus:
            self.bus.emit(ev.Music(now(self.env), self.name, on))
        self.music_sensor.set_truth(on)
        if self.running is not None:
            self._check_needs()

    def _set_stimulus(self, k: int, perceived: bool) -> None:
        # Sensor k (USER, MUSIC) now perceives, or stops perceiving, its stimulus.
        # Only the stimulus' own variable is brought to now (the drives' rates do not change).
        t = now(self.env)
        if perceived:
            self._back_at[k] = t
            self.clock.set_rate(4 + k, self._gain[k])
        else:
            self._lost_at[k] = t
            self.clock.set_rate(4 + k, self._decay[k])
        if self.bus:
            sensor = self.user if k == USER else self.music_sensor
            self.bus.emit(ev.Perception(t, self.name, sensor.name, perceived, sensor.truth))
            self.emit_drives()
        running = self.running
        if running is not None and self._needy[running]:
            self._check_needs(k if self._hold and not perceived else None)

    def _check_needs(self, lost: int | None = None) -> None:
        """D-6: a behaviour that loses what it needs stops there and fails.

        D-19: with a positive hold, a sensor that stops perceiving ends the behaviour only if it
        stays lost for the whole hold (``lost``: the sensor that just did; its verdict is
        deferred to ``lost_at + hold``). Each loss is judged on its own length: while one sensor
        is within its hold, another's loss, or a person coming or going, ends the behaviour only
        if what it needs is truly gone."""
        running = self.running
        if running is None or self._losing:
            return
        need_user, need_music = self._needs[running]
        if not (need_user or need_music):
            return
        truth = self._need_truth  # needs_met(running), inlined
        if self._hold:
            # A needed sensor that does not perceive lost it during this behaviour (its start
            # needed it perceived), so it is within its hold: its own check is pending.
            if truth and ((need_user and self.present <= 0) or (need_music and not self.music.on)):
                self._lose()
            elif lost is not None and (need_user if lost == USER else need_music):
                deadline = self.env.now + self._hold
                check = self.env.timeout(self._hold)
                check.callbacks.append(
                    lambda _, k=lost, at=self.env.now, run=self._execution: self._held_check(
                        k, at, run, deadline
                    )
                )
            return
        if (not need_user or (self.user.perceived and (self.present > 0 or not truth))) and (
            not need_music or (self.music_sensor.perceived and (self.music.on or not truth))
        ):
            return
        self._lose()

    def _held_check(self, k: int, lost_at: int, execution: int, deadline: int) -> None:
        # The hold of sensor k's loss at ``lost_at`` is over: the loss counts if the sensor did
        # not perceive again before the deadline (back at the deadline itself is too late, so
        # the order of events at that instant does not matter) and was not lost anew since
        # (that loss has a check of its own).
        if execution != self._execution or self.running is None or self._losing:
            return
        if self._lost_at[k] != lost_at:
            return
        sensor = self.user if k == USER else self.music_sensor
        if sensor.perceived and self._back_at[k] < deadline:
            return
        self._lose()

    def _lose(self) -> None:
        # The behaviour ends now: what waits for its end is handed a wake-up at once (URGENT,
        # where an interrupt of a process waiting for it would come), and finish() sees why.
        self._losing = True
        redirect(self.env, self._waiting, LOST)

    def emit_drives(self) -> None:
        """Tell subscribers the drives and stimuli now and their rates from now on."""
        self.clock.sync()
        self._emit_synced_drives()

    def _emit_synced_drives(self) -> None:
        # emit_drives() where the caller has just synced the clock at this instant (a second
        # sync there changes nothing).
        c = self.clock
        self._unreported = False
        self.bus.emit(ev.Drives(c.now_ms, self.name, tuple(c.values), tuple(c.rates)))

    # ----------------------------------------------------------------- processes
    def wait_for_dominance(self) -> Generator[simpy.Event, object, int]:
        """D-3: idle, tick by tick, until some motivation has passed the threshold."""
        while (m := self.decide_dominant()) is None:
            yield self.env.timeout(self.model.tick_ms)
        return m

    def execute(self, behaviour: int) -> Generator[simpy.Event, object, Outcome]:
        """Run one behaviour to its end (``yield from`` it inside a process): :meth:`begin`,
        wait for its end, :meth:`finish`.

        Needs missing at the start: a failed attempt of ``failure_ms`` with no effects (D-6).
        Otherwise its effects apply for a duration drawn now (D-5) unless what it needs is lost
        first (outcome ``lost``; effects so far stay). A successful turn_on_music switches the
        player on at its end.
        """
        try:
            yield self.begin(behaviour)
        except simpy.Interrupt:  # someone else's interrupt also ends it as lost
            self._losing = True
        return self.finish()

    def begin(
        self,
        behaviour: int,
        then: Callable[[Wakeup], object] | None = None,
        state: int | None = None,
        inline_failure: bool = False,
    ) -> Wakeup | None:
        """Start ``behaviour`` now (the first half of :meth:`execute`): the wake-up that comes
        up when it ends (at its drawn end, or at once, URGENT, when what it needs is lost:
        whatever waits for the wake-up then waits for that one). ``then`` is called with it
        (a process may instead wait for it); :meth:`finish` then ends the behaviour.
        ``state``: the perceived state now, if the caller has it (for the record).

        ``inline_failure``: when the attempt fails and its end would be the run's very next
        event (:func:`~minisim.sim.simpy_fast.comes_next`), the clock moves there and None is
        returned instead of a wake-up: the caller ends the attempt at once, as ``then`` would
        have (a fixed policy failing again and again while nothing else happens)."""
        env, clock = self.env, self.clock
        if clock.now_ms != now(env):  # a decision point has just synced it, most of the time
            clock.sync()
        self._start_ms = start = clock.now_ms
        self._before = (
            self._deficits if clock.tick == self._deficits_tick else self._synced_deficits()
        )
        self._behaviour = behaviour
        need_user, need_music = self._needs[behaviour]
        feasible = self._feasible = not (need_user or need_music) or self.needs_met(behaviour)
        bus = self.bus
        if bus:
            if state is None:
                state = -1 if self.dominant_motivation is None else self.perceived_state()
            bus.emit(ev.BehaviourStarted(start, self.name, behaviour, state, feasible))
        if not feasible:
            if self._unreported:  # the idle rates hold on: the record conclude() left out
                self._emit_synced_drives()
            if inline_failure and comes_next(env, self.model.failure_ms):
                return None
            return call_later(env, self.model.failure_ms, then)
        duration = self._samplers[behaviour]()
        if self._duration_scale != 1.0:  # D-20; the same draws, so CRN holds across scales
            duration = max(1, round(duration * self._duration_scale))
        self._execution += 1
        self._losing = False
        self.running = behaviour  # its effects apply (D-4), from the next tick on
        clock.rates[:4] = self._behaviour_rates[behaviour]
        if bus:
            self._emit_synced_drives()
        self._waiting = w = call_later(env, duration, then)
        return w

    def _end(self, report: bool = True) -> str:
        """Bring the clock to now and end the running behaviour (the idle rates again; a
        finished *turn on music* switches the player on): its outcome (D-6). Without
        ``report`` the subscribers do not hear the idle rates until begin()."""
        clock = self.clock
        clock.sync()
        if not self._feasible:
            return FAILED
        # LOST when _lose() handed the wake-up's waiters one of its own.
        outcome = LOST if self._losing else SUCCESS
        self.running = None
        clock.rates[:4] = self._idle_rates
        if self.bus:
            if report:
                self._emit_synced_drives()
            else:
                self._unreported = True
        self._losing = False
        if outcome == SUCCESS and self._behaviour == TURN_ON_MUSIC:
            self.music.turn_on()
        return outcome

    def finish(self) -> Outcome:
        """End the behaviour :meth:`begin` started, now that its wake-up has come up: how it
        went, and the deficits at its start and end."""
        clock = self.clock
        behaviour = self._behaviour
        outcome = self._end()
        if clock.tick == self._deficits_tick:
            after = self._deficits
        else:  # _synced_deficits() inlined: a new tick, most of the time
            v, (i0, i1, i2, i3) = clock.values, self._ideals
            after = self._deficits = (
                abs(v[0] / _F - i0),
                abs(v[1] / _F - i1),
                abs(v[2] / _F - i2),
                abs(v[3] / _F - i3),
            )
            self._deficits_tick = clock.tick
        # tuple.__new__: NamedTuple's generated __new__ costs ~120 ns more (see learners.base).
        start = self._start_ms
        end = clock.now_ms  # the time, read by the sync after the wait
        return _tuple_new(Outcome, (behaviour, outcome, start, end - start, self._before, after))

    def conclude(
        self, then_begin: bool = False
    ) -> tuple[str, int, tuple[float, ...], tuple[float, ...], int]:
        """:meth:`finish` then :meth:`decide_state`, in one (the learner's decision point after
        each behaviour): ``(outcome, duration_ms, before, after, next state)``. The same
        arithmetic as the two (tested against them).

        ``then_begin``: the caller calls :meth:`begin` at this instant. The drives' record of
        the idle rates is then left to begin(), which reports the drives anyway (a feasible
        behaviour's rates replace the idle ones at the same tick; a failing one keeps them): a
        traced run makes one drive record fewer per behaviour, and its trace has the same
        messages (when the behaviour ends exactly at an hour's end, the hour's overview comes
        after this instant's decision messages instead of before them)."""
        clock = self.clock
        outcome = self._end(report=not then_begin)
        d = self._synced_deficits()
        dominant = self._decide_synced()  # Eq. 7 and D-3, on the deficits just cached
        assert dominant is not None
        s2 = (
            dominant * 4
            + (2 if self.user.perceived else 0)
            + (1 if self.music_sensor.perceived else 0)
        )
        return outcome, clock.now_ms - self._start_ms, self._before, d, s2

    def sample_lazily(self, every_ms: int, record: Callable[[int, float], None]) -> None:
        """What :meth:`sampler` records, without its process: each sample is recorded when the
        clock next syncs at or after its time (:class:`minisim.sim.samples.LazySamples`). A
        sample is not a record on the bus: a run with subscribers keeps the process. Exact
        integrator only."""
        if isinstance(self.clock, TickClock):
            raise ValueError("lazy samples need the exact integrator's closed form")
        self._lazy_samples = samples.LazySamples(self.clock, self._ideals, every_ms, record)

    def flush_samples(self, end_ms: int) -> None:
        """Record the lazy samples before ``end_ms`` not recorded yet (those a sampler process
        would have recorded running to ``end_ms``, the end of a slice)."""
        if self.clock.due_ms < end_ms:  # never without sample_lazily()
            assert self._lazy_samples is not None
            self._lazy_samples.due(end_ms - 1)

    def stop_samples(self) -> None:
        """No lazy sample after this (the run is over, its samples flushed): a later sync, such
        as the last look at the drives for the subscribers, is no sampling instant of the run."""
        self.clock.due_ms = NEVER

    def sampler(
        self, every_ms: int, record: Callable[[int, float], None]
    ) -> Generator[simpy.Event, object, None]:
        """SimPy process: sample the wellbeing every ``every_ms`` from t = 0, handing each
        ``(t_ms, wellbeing)`` to ``record`` (:func:`minisim.sim.samples.sampler`)."""
        return samples.sampler(
            self.env, self.clock, self.wellbeing, self.bus, self.name, every_ms, record
        )
