"""The compiled loop's inputs for one (scenario, seed, policy): its parameter and state arrays,
the household's presence spans and its random streams, each made as the SimPy path makes it.

What the robot cannot change is drawn here, in Python, from the very streams and functions the
SimPy path uses (people's intervals, bursts of time-of-day windows); what depends on what the
robot does (its behaviours' durations, which burst sequence a sensor reads) is drawn in the
loop, from the same Generators in the same blocks.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from minisim.household.people import intervals
from minisim.measure.accumulators import NEUMAIER
from minisim.model import drives as eq
from minisim.model.config import Learner, Model, Scenario, SensorNoise
from minisim.model.distributions import Exponential, Fixed, LogNormal, Uniform
from minisim.model.spaces import BEHAVIOURS, N_STATES, STIMULI
from minisim.rng import Streams
from minisim.sim.kernel import layout as k
from minisim.sim.perception import NEVER, WindowedBursts
from minisim.units import time_of_day_ms

#: Events queued at once, at most (a run that would queue more falls back to SimPy).
HEAP = 4096


def unsupported(scenario: Scenario) -> str | None:
    """Why the compiled loop cannot run ``scenario``'s fixed policies, or None if it can."""
    model = scenario.model
    if model.integrator != "exact":
        return "the tick integrator (the loop integrates in closed form)"
    if len(model.drives) != 4 or len(model.stimuli) != 2 or len(model.behaviours) != 8:
        return "a model that is not four drives, two stimuli and eight behaviours"
    for d in model.drives:
        if len(set(d.stimuli)) != len(d.stimuli):
            return "a drive boosted twice by one stimulus"
    for b in model.behaviours:
        if not isinstance(b.duration, LogNormal | Uniform | Fixed | Exponential):
            return f"a behaviour duration of kind {type(b.duration).__name__}"
    for person in scenario.people:
        if person.perception is not None:
            return f"person {person.name!r} has misses of their own (D-28)"
    return None


def learning_unsupported(scenario: Scenario, learners: Sequence[tuple[str, Learner]]) -> str | None:
    """Why the compiled loop cannot run a world of ``scenario`` with ``learners``, or None."""
    why = unsupported(scenario)
    if why is not None:
        return why
    if not learners:
        return "a world without learners"
    if len(learners) > k.MAXL:
        return f"more than {k.MAXL} learners in one world"
    for lid, cfg in learners:
        if cfg.kind not in ("q_learning", "q_lambda", "dyna_q_plus"):
            return f"learner {lid!r} of kind {cfg.kind!r} among learners"
        if cfg.kind == "dyna_q_plus" and cfg.planning_choice != "uniform":
            return f"learner {lid!r}'s planning_choice {cfg.planning_choice!r} (D-17)"
    return None


def _durations(model: Model) -> tuple[list[int], list[float], list[float]]:
    kinds, a, b = [], [], []
    for behaviour in model.behaviours:
        d = behaviour.duration
        if isinstance(d, LogNormal):
            kinds.append(k.LOGNORMAL)
            a.append(float(d.median_ms))
            b.append(d.sigma)
        elif isinstance(d, Uniform):
            kinds.append(k.UNIFORM)
            a.append(float(d.low_ms))
            b.append(float(d.high_ms - d.low_ms))
        elif isinstance(d, Exponential):
            kinds.append(k.EXPONENTIAL)
            a.append(float(d.mean_ms))
            b.append(0.0)
        else:
            kinds.append(k.FIXED_MS)
            a.append(float(d.value_ms))
            b.append(0.0)
    return kinds, a, b


#: The agent that picks a behaviour at random at every decision (D-22), in place of a policy.
RANDOM = "random"


def parameters(
    scenario: Scenario, policy: tuple[int, ...] | str, warmup_ms: int
) -> tuple[np.ndarray, np.ndarray]:
    """``p`` and ``q``: the model's numbers as :class:`minisim.sim.robot.Robot` computes them
    (the same fixed-point rates, the same divisors), the run's times and the policy (or
    :data:`RANDOM`)."""
    model = scenario.model
    p = np.zeros(k.N_PARAMS, np.int64)
    q = np.zeros(k.N_FPARAMS, np.float64)
    p[k.TICK_MS] = model.tick_ms
    p[k.END_MS] = scenario.duration_ms
    p[k.WARMUP_MS] = warmup_ms
    p[k.SAMPLE_MS] = scenario.metrics.sample_ms
    p[k.FAILURE_MS] = model.failure_ms
    p[k.HOLD_MS] = model.track_hold_ms
    p[k.MUSIC_ON_MS] = model.music_on_ms
    p[k.MUSIC_RESTART] = model.music_restart
    p[k.NEED_TRUTH] = model.need_rule == "present_and_perceived"
    p[k.HYSTERESIS] = model.dominance == "hysteresis"
    p[k.REWARD_REST] = model.reward_deficits == "rest"
    p[k.NEUMAIER] = NEUMAIER
    p[k.TURN_ON_MUSIC] = BEHAVIOURS.index("turn_on_music")
    p[k.SCALED] = model.duration_scale != 1.0
    drift = [d.drift * model.drift_scale for d in model.drives]
    p[k.IDLE_RATE : k.IDLE_RATE + 4] = [eq.to_fixed(x) for x in drift]
    p[k.GAIN : k.GAIN + 2] = [eq.to_fixed(s.gain) for s in model.stimuli]
    p[k.DECAY : k.DECAY + 2] = [-eq.to_fixed(s.decay) for s in model.stimuli]
    for i, b in enumerate(model.behaviours):
        rates = [eq.to_fixed(x) for x in eq.net_rates(drift, b.effects, model.effects)]
        p[k.B_RATE + 4 * i : k.B_RATE + 4 * i + 4] = rates
        p[k.NEED_USER + i] = "user" in b.needs
        p[k.NEED_MUSIC + i] = "music" in b.needs
    kinds, a, b = _durations(model)
    p[k.DUR_KIND : k.DUR_KIND + 8] = kinds
    q[k.DUR_A : k.DUR_A + 8] = a
    q[k.DUR_B : k.DUR_B + 8] = b
    q[k.DUR_SCALE] = model.duration_scale
    if policy == RANDOM:
        p[k.RANDOM_AGENT] = 1
    else:
        p[k.POLICY : k.POLICY + N_STATES] = policy
    user, music = STIMULI.index("user"), STIMULI.index("music")
    for i, d in enumerate(model.drives):
        ks = [STIMULI.index(x) for x in d.stimuli]
        p[k.BOOST_USER + i] = user in ks
        p[k.BOOST_MUSIC + i] = music in ks
        q[k.DIVISOR + i] = len(ks) * model.stimulus_scale  # Motivation._boosted's N * scale
        q[k.IDEAL + i] = d.ideal
    q[k.THRESHOLD] = model.dominance_threshold
    return p, q


def state(model: Model) -> np.ndarray:
    """``s`` at t = 0: the clock as the robot builds it, nothing running, no block drawn."""
    s = np.zeros(k.N_SLOTS, np.int64)
    values = [d.initial for d in model.drives] + [0.0, 0.0]
    lo = [d.low for d in model.drives] + [x.low for x in model.stimuli]
    hi = [d.high for d in model.drives] + [x.high for x in model.stimuli]
    s[k.V : k.V + 6] = [eq.to_fixed(x) for x in values]
    s[k.LO : k.LO + 6] = [eq.to_fixed(x) for x in lo]
    s[k.HI : k.HI + 6] = [eq.to_fixed(x) for x in hi]
    drift = [d.drift * model.drift_scale for d in model.drives]
    s[k.R : k.R + 4] = [eq.to_fixed(x) for x in drift]
    s[k.R + 4 : k.R + 6] = [-eq.to_fixed(x.decay) for x in model.stimuli]
    for slot in (k.DOM, k.RUNNING, k.BEHAVIOUR, k.STATE):
        s[slot] = -1
    s[k.LOST_AT : k.LOST_AT + 2] = -1
    s[k.BACK_AT : k.BACK_AT + 2] = -1
    s[k.POS : k.POS + k.N_BLOCKS] = k.BLOCK  # every block empty: drawn at first use
    s[k.NEXT_TAIL] = k.NEVER  # no extra sampler
    return s


def _table(bursts: WindowedBursts, end_ms: int) -> list[tuple[int, int]]:
    # The sequence as the sensor would draw it, up to its first burst starting at the end.
    rows = []
    while True:
        start, stop = bursts.start, bursts.end
        if start == NEVER:
            rows.append((k.NEVER, k.NEVER))
            return rows
        rows.append((int(start), int(stop)))
        if start >= end_ms:
            return rows
        bursts.active(stop)  # draws the burst after this one (and only it)


def household(
    scenario: Scenario,
    seed: int,
    p: np.ndarray,
    q: np.ndarray,
    agent: str,
    learners: tuple[np.random.Generator, ...] = (),
) -> tuple[tuple[np.random.Generator, ...], np.ndarray, np.ndarray, np.ndarray]:
    """The streams, burst tables and presence spans of household ``seed`` (build_household's),
    the stream of the agent named ``agent`` and the ``learners``' own (each learner's
    Generator, at most :data:`~minisim.sim.kernel.layout.MAXL`), filling in ``p`` and ``q``'s
    burst parameters."""
    streams = Streams(seed)
    gens = [streams.durations().rng]
    tables: list[tuple[int, int]] = []
    tod = time_of_day_ms(scenario.start)
    sensors: tuple[tuple[str, SensorNoise], ...] = (
        ("user", scenario.perception.user),
        ("music", scenario.perception.music),
    )
    for j, (name, noise) in enumerate(sensors):
        for i, kind in enumerate(("miss", "false")):
            seq = 2 * j + i
            stream = streams.perception(name, kind)
            gens.append(stream.rng)
            rate = noise.miss_rate if kind == "miss" else noise.false_rate
            mean = noise.miss_ms if kind == "miss" else noise.false_ms
            if noise.by_time:  # D-27: drawn here, with the window's values at each moment
                windows = [
                    (
                        w.start_ms,
                        w.end_ms,
                        *(
                            (w.miss_rate, w.miss_ms)
                            if kind == "miss"
                            else (w.false_rate, w.false_ms)
                        ),
                    )
                    for w in noise.by_time
                ]
                p[k.SEQ_MODE + seq] = k.TABLE_BURSTS
                p[k.SEQ_OFFSET + seq] = len(tables)
                tables += _table(
                    WindowedBursts(rate, mean, windows, tod, stream), scenario.duration_ms
                )
            elif rate > 0:
                p[k.SEQ_MODE + seq] = k.RANDOM_BURSTS
                q[k.GAP_MEAN + seq] = mean * (1 - rate) / rate  # RandomBursts' gap
                q[k.BURST_MEAN + seq] = mean
            else:
                p[k.SEQ_MODE + seq] = k.NO_BURSTS
    spans: list[tuple[int, int]] = []
    people = np.zeros((len(scenario.people), 4), np.int64)
    for i, person in enumerate(scenario.people):
        first = len(spans)
        spans += intervals(
            person, streams.person(person.name), scenario.start, scenario.duration_ms
        )
        people[i] = (first, len(spans), first, 0)
    gens.append(streams.learner(agent))  # a random agent's choices (D-22)
    # One Generator type for every call, so one compilation: the slots of absent learners
    # hold one that is never drawn from.
    gens += [*learners, *[gens[-1]] * (k.MAXL - len(learners))]
    bursts = np.array(tables or [(k.NEVER, k.NEVER)], np.int64).reshape(-1, 2)
    span_array = np.array(spans or [(0, 0)], np.int64).reshape(-1, 2)
    return tuple(gens), bursts, span_array, people
