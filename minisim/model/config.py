"""The configuration of a run, as frozen attrs records, with docs/model.md's values as defaults.

This module is the single home of Table 1 and Table 2 (and of every D-n default): a scenario file
overrides any of them, :mod:`minisim.scenario` turns TOML into these records. Times are integer
milliseconds of simulated time (D-1), rates are per tick unless the field says otherwise.
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Sequence
from typing import Literal

import attrs

from minisim.model.distributions import Distribution, Exponential, Fixed, LogNormal, Uniform
from minisim.model.spaces import BEHAVIOURS, DRIVES, LEARNER_IDS
from minisim.units import ALL_DAYS, DAY, HOUR, MINUTE, SECOND  # times re-exported: in ms


@attrs.frozen
class Drive:
    """One biological variable (Table 1). ``drift`` is per tick, or per ``[model] drift_per``
    (D-16, D-18)."""

    initial: float
    ideal: float
    drift: float
    stimuli: tuple[str, ...]
    low: float = 0.0
    high: float = 100.0


@attrs.frozen
class Stimulus:
    """A stimulus intensity (§IV-B1): +gain per tick while perceived, -decay while not."""

    gain: float = 2.0
    decay: float = 1.0
    low: float = 0.0
    high: float = 100.0


@attrs.frozen
class Behaviour:
    """One behaviour (Table 2): per-tick effects on the four drives, needs and duration (D-5)."""

    effects: tuple[float, float, float, float]
    needs: frozenset[str]
    duration: Distribution


def _drives() -> tuple[Drive, ...]:
    # Table 1: tiredness, boredom, social, knowledge.
    return (
        Drive(initial=0.0, ideal=0.0, drift=0.1, stimuli=()),
        Drive(initial=0.0, ideal=0.0, drift=0.3, stimuli=("user", "music")),
        Drive(initial=100.0, ideal=100.0, drift=-0.2, stimuli=("user",)),
        Drive(initial=100.0, ideal=100.0, drift=-0.3, stimuli=()),
    )


def _behaviours() -> tuple[Behaviour, ...]:
    # Table 2 effects (per tick). Durations are not in the paper (D-5): these defaults follow
    # the scale of the later MiRo architecture (behaviours of about 5-60 s, sleep ~54 s) and let
    # a dance fit inside the music's 120 s.
    s = SECOND
    table = {
        "sleep": ((-0.5, -0.1, 0.1, 0.1), (), LogNormal(median_ms=54 * s, sigma=0.3)),
        "wait": ((-0.25, 0.0, 0.0, 0.0), (), Uniform(low_ms=5 * s, high_ms=20 * s)),
        "dance": ((0.3, -0.5, 0.0, 0.0), ("music",), Uniform(low_ms=20 * s, high_ms=60 * s)),
        "play_game": ((0.2, -0.5, 0.2, 0.0), ("user",), LogNormal(median_ms=30 * s, sigma=0.4)),
        "talk_alone": ((0.2, 0.0, 0.5, 0.0), (), Uniform(low_ms=10 * s, high_ms=30 * s)),
        "talk_with_user": (
            (0.2, -0.2, 0.5, 0.0),
            ("user",),
            LogNormal(median_ms=30 * s, sigma=0.4),
        ),
        "search_information": ((0.2, 0.0, 0.0, 0.5), (), Uniform(low_ms=10 * s, high_ms=40 * s)),
        "turn_on_music": ((0.0, 0.0, 0.0, 0.0), (), Uniform(low_ms=3 * s, high_ms=6 * s)),
    }
    return tuple(
        Behaviour(effects=e, needs=frozenset(n), duration=d)
        for e, n, d in (table[name] for name in BEHAVIOURS)
    )


@attrs.frozen
class Model:
    """Every equation parameter of docs/model.md §1-6, each D-n switchable."""

    tick_ms: int = 200
    integrator: Literal["exact", "tick"] = "exact"  # D-1
    effects: Literal["add", "replace"] = "add"  # D-4
    # D-16, D-18: Table 1's drifts are per this duration, applied tick by tick; None is per tick
    # (the literal reading), 1000 is D-16's per second.
    drift_per_ms: int | None = None
    stimulus_scale: float = 100.0  # D-2
    dominance: Literal["threshold", "hysteresis"] = "threshold"  # D-3
    dominance_threshold: float = 20.0
    reward_deficits: Literal["all", "rest"] = "all"  # D-8
    failure_ms: int = 2 * SECOND  # D-6
    need_rule: Literal["present_and_perceived", "perceived"] = "present_and_perceived"  # D-6
    track_hold_ms: int = 0  # D-19: a perception loss shorter than this does not end a behaviour
    duration_scale: float = 1.0  # D-20: every behaviour's drawn duration (D-5) times this
    music_on_ms: int = 120 * SECOND  # D-7
    music_restart: bool = True  # D-7
    drives: tuple[Drive, ...] = attrs.field(factory=_drives)
    stimuli: tuple[Stimulus, ...] = attrs.field(factory=lambda: (Stimulus(), Stimulus()))
    behaviours: tuple[Behaviour, ...] = attrs.field(factory=_behaviours)

    @property
    def drift_scale(self) -> float:
        """What Table 1's drift is multiplied by to give the change per tick (D-18)."""
        return 1.0 if self.drift_per_ms is None else self.tick_ms / self.drift_per_ms


@attrs.frozen
class Exploration:
    """Boltzmann with the paper's schedule (Eq. 8, D-9) or ε-greedy."""

    kind: Literal["boltzmann", "epsilon_greedy"] = "boltzmann"
    t0: float = 100.0
    dr: float = -0.002  # D-9
    t_min: float = 0.1  # D-9
    epsilon: float = 0.1


@attrs.frozen
class Learner:
    """One learner's parameters (docs/model.md §7). ``alpha`` None means 1/n(s,a) (D-10).

    ``planning_choice`` (D-17, Dyna-Q+ only) is how a planning step picks its pair: uniformly
    among the eligible pairs, or an eligible state and then its action by the learner's
    Boltzmann exploration at that state's temperature (the paper's "simulated interactions").

    ``kind = "fixed"`` is no learner: an agent acting by ``policy``
    (:mod:`minisim.model.policies`), a
    name (``"paper"``, ``"hand_rule"``, resolved against the model when the run is built) or 16
    behaviour indices; it ignores every learning parameter. ``kind = "random"`` is no learner
    either: an agent choosing a behaviour uniformly at random at every decision, from its own
    stream (D-22: the baseline of what there is to learn)."""

    kind: Literal["q_learning", "q_lambda", "dyna_q_plus", "fixed", "random"]
    gamma: float = 0.8
    alpha: float | None = None
    q_init: float = 0.0  # D-15
    lam: float = 0.8
    planning_steps: int = 10
    min_samples: int = 5
    kappa: float = 0.001  # D-11
    count_planning: bool = True  # D-10
    planning_choice: Literal["uniform", "boltzmann"] = "uniform"  # D-17
    exploration: Exploration = attrs.field(factory=Exploration)
    policy: str | tuple[int, ...] | None = None
    #: The policy file it was read from (an input of the run: never an output), if any.
    policy_source: str = attrs.field(default="", repr=False)


def _learners() -> tuple[tuple[str, Learner], ...]:
    return tuple((name, Learner(kind=name)) for name in LEARNER_IDS)


@attrs.frozen
class Learning:
    """Which learners run and how they are compared (D-13)."""

    mode: Literal["shared", "twins"] = "shared"
    acting: str = "dyna_q_plus"
    learners: tuple[tuple[str, Learner], ...] = attrs.field(factory=_learners)


@attrs.frozen
class Visit:
    """A daily interval [start, end) in ms after midnight; ``end`` past 24 h crosses midnight.
    ``days``: the weekdays (0 = Monday) it happens on; a visit crossing midnight belongs to the
    day it starts (D-26)."""

    start_ms: int
    end_ms: int
    days: frozenset[int] = ALL_DAYS


@attrs.frozen
class Scripted:
    """Daily visits, each end point moved by a uniform jitter in [-jitter, +jitter] every day."""

    visits: tuple[Visit, ...]
    jitter_ms: int = 0


@attrs.frozen
class RateWindow:
    """Poisson arrivals at ``per_hour`` between two times of day (``end`` may pass 24 h)."""

    start_ms: int
    end_ms: int
    per_hour: float
    days: frozenset[int] = ALL_DAYS


@attrs.frozen
class Poisson:
    """Arrivals while away from the robot at a time-of-day rate; each stay drawn from ``stay``."""

    arrivals: tuple[RateWindow, ...]
    stay: Distribution = Exponential(mean_ms=30 * MINUTE)


@attrs.frozen
class Calendar:
    """A person's iCalendar file (D-29), its text kept with the scenario: a run, a worker and a
    digest need no file. ``path`` is where it was read (for messages), not part of a run's
    identity; ``timezone`` is the scenario's (the wall time its zoned events are read in)."""

    text: str
    timezone: str | None = None
    path: str = attrs.field(default="", repr=False, eq=False)


@attrs.frozen
class Person:
    """One person of the household: when they come (``schedule``), and the dates they are not
    home at all (``away``: inclusive (first, last) spans; ``from_date``/``until_date``: when they
    are part of the household at all), D-26."""

    name: str
    schedule: Scripted | Poisson
    #: How well the person detector sees this person (D-28): their own missed-detection
    #: bursts, (fraction of their presence, mean burst ms); None: only the sensor's.
    perception: tuple[float, int] | None = None
    away: tuple[tuple[dt.date, dt.date], ...] = ()
    from_date: dt.date | None = None
    until_date: dt.date | None = None
    #: Dated visits and all-day absences from an iCalendar file, besides ``schedule`` (D-29).
    #: Not in repr: a scenario without calendars keeps the identity it had before they existed
    #: (:func:`minisim.runner.keys.scenario_digest` adds the calendars to it).
    calendar: Calendar | None = attrs.field(default=None, repr=False)


@attrs.frozen
class SensorNoise:
    """Perception errors of one sensor (docs/model.md §10).

    ``miss_rate``: long-run fraction of the time the thing is there but not perceived, in bursts of
    mean ``miss_ms``; ``false_rate``: fraction of the time it is absent but perceived, in bursts of
    mean ``false_ms``. Burst and gap lengths are exponential.
    """

    miss_rate: float = 0.0
    miss_ms: int = 3 * SECOND
    false_rate: float = 0.0
    false_ms: int = 2 * SECOND
    #: Time-of-day windows with their own values (D-27), the sensor's holding outside them.
    by_time: tuple[NoiseWindow, ...] = ()


@attrs.frozen
class NoiseWindow:
    """A sensor's values between two times of day (``end_ms`` past 24 h crosses midnight),
    every value resolved (those a window does not give are the sensor's)."""

    start_ms: int
    end_ms: int
    miss_rate: float
    miss_ms: int
    false_rate: float
    false_ms: int


@attrs.frozen
class Perception:
    user: SensorNoise = SensorNoise()
    music: SensorNoise = SensorNoise()


@attrs.frozen
class Metrics:
    """What the run records for its summary: wellbeing samples, the window for its means, and
    the warm-up after which a run's value is measured (:mod:`minisim.measure.value`)."""

    sample_ms: int = MINUTE
    window_ms: int = 5 * HOUR
    warmup_ms: int = HOUR
    #: After a run, each learner's greedy policy is evaluated on this many held-out households
    #: (0: not at all), each simulated for ``judge_ms`` (at most the run's own duration).
    judge_households: int = 4
    judge_ms: int = DAY


@attrs.frozen
class Trace:
    """What the MCAP trace records beyond every event: Q-table snapshots, optional regular drive
    samples, and how often the file is flushed to disk (all in simulated time: the trace holds
    nothing from the wall clock)."""

    qtable_every_ms: int = 10 * MINUTE
    drives_hz: float = 0.0
    flush_every_ms: int = HOUR


@attrs.frozen
class Scenario:
    """A whole run's configuration: one frozen object built from one scenario file."""

    name: str
    start: dt.datetime = dt.datetime(2020, 9, 14, 8, 0)
    duration_ms: int = 5 * DAY
    description: str = ""
    model: Model = Model()
    learning: Learning = Learning()
    people: tuple[Person, ...] = ()
    perception: Perception = Perception()
    metrics: Metrics = Metrics()
    trace: Trace = Trace()
    source_path: str = ""
    source_text: str = ""
    #: The files ``source_text`` extends, nearest first, as ``(path, text)``: with it, the run's
    #: files are complete (a trace can keep them all). Not in repr: the fields above hold what
    #: they mean, so a run's identity (a sweep's digest) does not depend on where it was written.
    extends_sources: tuple[tuple[str, str], ...] = attrs.field(default=(), repr=False)
    #: The IANA time zone whose wall time the simulated clock shows (D-29): only calendars
    #: read it (each :class:`Calendar` holds it, so it is in their identity).
    timezone: str | None = attrs.field(default=None, repr=False)
    #: Which day a household starts on (D-30): ``"fixed"``, the ``start`` date for every seed;
    #: ``"by_seed"``, ``start`` plus (seed mod 7) days, so the households of different seeds
    #: meet different weekdays of a weekly routine (:func:`run_start`).
    start_day: str = attrs.field(default="fixed", repr=False)
    #: What the checker found odd but runnable (an away date outside the run, a calendar with
    #: no event in it): the faces print them. Not part of the run.
    warnings: tuple[str, ...] = attrs.field(default=(), repr=False, eq=False)


def for_seed(scenario: Scenario, seed: int) -> Scenario:
    """The scenario a run with ``seed`` lives (D-30): with ``start_day = "by_seed"`` its start
    moved by (seed mod 7) days, then fixed (applying it again changes nothing)."""
    if scenario.start_day != "by_seed":
        return scenario
    start = scenario.start + dt.timedelta(days=seed % 7)
    return attrs.evolve(scenario, start=start, start_day="fixed")


def weekly_routine(scenario: Scenario) -> bool:
    """Whether someone's visits or arrivals depend on the weekday, or come from a calendar
    (D-26, D-29): a day of such a household is not any other day."""
    for person in scenario.people:
        if person.calendar is not None:
            return True
        schedule = person.schedule
        spans = schedule.visits if isinstance(schedule, Scripted) else schedule.arrivals
        if any(span.days != ALL_DAYS for span in spans):
            return True
    return False


def spread_over_week(seeds: Sequence[int]) -> tuple[int, ...]:
    """D-31: the same set of households with their start days (D-30's seed mod 7) spread over
    the week: the first seed is kept, and seed ``i`` moved to the nearest seed below it that
    starts ``i`` days after the first (mod 7). Seven consecutive households of a set then meet
    every weekday, where spawned seeds met them at random (six might all miss the weekend).
    Each stays a 63-bit seed of its own: a run with it replays the household (``--seed``)."""
    if not seeds:
        return ()
    first = seeds[0] % 7
    out = []
    for i, seed in enumerate(seeds):
        moved = seed - seed % 7 + (first + i) % 7
        out.append(moved if moved < 2**63 else moved - 7)
    return tuple(out)


__all__ = [
    "DAY",
    "HOUR",
    "MINUTE",
    "SECOND",
    "Behaviour",
    "Calendar",
    "Drive",
    "Exploration",
    "Exponential",
    "Fixed",
    "Learner",
    "Learning",
    "LogNormal",
    "Metrics",
    "Model",
    "NoiseWindow",
    "Perception",
    "Person",
    "Poisson",
    "RateWindow",
    "Scenario",
    "Scripted",
    "SensorNoise",
    "Stimulus",
    "Trace",
    "Uniform",
    "for_seed",
    "spread_over_week",
    "weekly_routine",
    "Visit",
    "DRIVES",
]
