"""The calibration knobs against hand calculations, in a real SimPy environment.

D-18 (``drift_per``): Table 1's drifts per a duration; D-19 (``track_hold``): a perception loss
shorter than the hold leaves a behaviour running; D-20 (``duration_scale``): every drawn
behaviour duration times a factor. Each knob's literal value must leave today's model as it is.
"""

from __future__ import annotations

import attrs
import numpy as np
import pytest
import simpy

from minisim import events as ev
from minisim import rng as seeding
from minisim.model import drives as eq
from minisim.model.config import Fixed, Model, Uniform
from minisim.model.spaces import BEHAVIOURS
from minisim.runner.summary import summarize
from minisim.scenario import ScenarioError, load_scenario
from minisim.sim import simulation
from minisim.sim.perception import NO_BURSTS, ScriptedBursts
from minisim.sim.robot import LOST, SUCCESS, Robot

PLAY = BEHAVIOURS.index("play_game")
DANCE = BEHAVIOURS.index("dance")
LOCKDOWN = "scenarios/lockdown-house.toml"


def fixed_model(ms: int = 60_000, **changes) -> Model:
    m = Model(**changes)
    return attrs.evolve(
        m, behaviours=tuple(attrs.evolve(b, duration=Fixed(ms)) for b in m.behaviours)
    )


def build(model: Model) -> tuple[simpy.Environment, Robot]:
    env = simpy.Environment()
    robot = Robot(env, model, seeding.stream(np.random.SeedSequence(0)), ev.Bus([]))
    return env, robot


def at(env: simpy.Environment, t_ms: int, fn, *args) -> None:
    def p():
        yield env.timeout(t_ms - env.now)
        fn(*args)

    env.process(p())


def play_once(env: simpy.Environment, robot: Robot, start_ms: int = 1_000):
    """Run play_game once from ``start_ms`` with someone home; the outcome."""
    out = []

    def proc():
        yield env.timeout(start_ms)
        out.append((yield from robot.execute(PLAY)))

    at(env, 0, robot.on_presence, "ana", True)
    env.process(proc())
    env.run()
    return out[0]


# ------------------------------------------------------------------ D-18: the drive time base
@pytest.mark.parametrize("drift_per_ms", [200, 500, 1000, 470, 3_000])
def test_drift_per_scales_every_drifts_per_tick_change_exactly(drift_per_ms: int) -> None:
    """After n ticks idle, each drive has moved n * drift * tick / drift_per (no drive clips)."""
    model = fixed_model()
    env, robot = build(attrs.evolve(model, drift_per_ms=drift_per_ms))
    start = [50.0, 50.0, 50.0, 50.0]
    robot.clock.values[:4] = [eq.to_fixed(x) for x in start]
    ticks = 100
    env.run(until=ticks * model.tick_ms)
    got = robot.values()[:4]
    for d, x0, x in zip(model.drives, start, got, strict=True):
        per_tick = d.drift * model.tick_ms / drift_per_ms
        # Hand calculation in the clock's fixed point: the per-tick rate is rounded to 1e-6
        # once, then added exactly per tick.
        assert x == pytest.approx(x0 + ticks * eq.to_fixed(per_tick) / eq.FIXED, abs=1e-9)
        assert x - x0 == pytest.approx(ticks * per_tick, abs=ticks * 1e-6)


def test_drift_per_one_tick_and_d16_second_are_the_old_readings() -> None:
    tick = load_scenario(LOCKDOWN, {"model.drift_per": "0.2s"})
    literal = load_scenario(LOCKDOWN)
    assert tick.model.drift_scale == literal.model.drift_scale == 1.0
    d16 = load_scenario(LOCKDOWN, {"model.drift_unit": "second"})
    per_second = load_scenario(LOCKDOWN, {"model.drift_per": "1s"})
    assert d16.model == per_second.model
    assert per_second.model.drift_scale == 0.2


def test_drift_per_and_drift_unit_together_is_a_located_error() -> None:
    with pytest.raises(ScenarioError, match=r"model\.drift_per.*found both"):
        load_scenario(LOCKDOWN, {"model.drift_per": "1s", "model.drift_unit": "second"})


# ------------------------------------------------------------------ D-19: the track hold
def _miss(robot: Robot, start_ms: int, end_ms: int) -> None:
    robot.user.set_noise(ScriptedBursts([(start_ms, end_ms)]), NO_BURSTS)


@pytest.mark.parametrize("miss_ms", [1, 500, 1_999])
def test_a_miss_shorter_than_the_hold_leaves_the_behaviour_running(miss_ms: int) -> None:
    env, robot = build(fixed_model(60_000, track_hold_ms=2_000))
    _miss(robot, 20_000, 20_000 + miss_ms)
    o = play_once(env, robot)
    assert o.outcome == SUCCESS and o.duration_ms == 60_000


@pytest.mark.parametrize("miss_ms", [2_000, 2_001, 30_000])
def test_a_miss_as_long_as_the_hold_ends_the_behaviour_at_loss_plus_hold(miss_ms: int) -> None:
    env, robot = build(fixed_model(60_000, track_hold_ms=2_000))
    _miss(robot, 20_000, 20_000 + miss_ms)
    o = play_once(env, robot)
    # Started at 1 s, perception lost at 20 s, the hold runs out at 22 s.
    assert o.outcome == LOST and o.start_ms + o.duration_ms == 22_000


def test_without_hold_any_miss_ends_the_behaviour_at_once_d6() -> None:
    env, robot = build(fixed_model(60_000))
    _miss(robot, 20_000, 20_001)
    o = play_once(env, robot)
    assert o.outcome == LOST and o.start_ms + o.duration_ms == 20_000


def test_each_miss_is_judged_on_its_own_length() -> None:
    """Two 1.5-s misses 0.1 s apart: neither lasts the 2-s hold, so nothing is lost."""
    env, robot = build(fixed_model(60_000, track_hold_ms=2_000))
    robot.user.set_noise(ScriptedBursts([(20_000, 21_500), (21_600, 23_100)]), NO_BURSTS)
    o = play_once(env, robot)
    assert o.outcome == SUCCESS


def test_the_user_truly_leaving_ends_the_behaviour_at_once_despite_the_hold() -> None:
    env, robot = build(fixed_model(60_000, track_hold_ms=5_000))
    at(env, 30_000, robot.on_presence, "ana", False)
    o = play_once(env, robot)
    assert o.outcome == LOST and o.start_ms + o.duration_ms == 30_000


def test_a_hold_check_does_not_reach_into_the_next_behaviour() -> None:
    """A loss during play (which then ends as planned) is not held against the next game."""
    env, robot = build(fixed_model(10_000, track_hold_ms=3_000))
    at(env, 0, robot.on_presence, "ana", True)
    # Lost at 10.5 s (play ends at 11 s), back at 11.2 s; the hold would run out at 13.5 s
    # while the second game (from 12 s) runs.
    _miss(robot, 10_500, 11_200)
    outcomes = []

    def proc():
        yield env.timeout(1_000)
        outcomes.append((yield from robot.execute(PLAY)))
        yield env.timeout(1_000)
        outcomes.append((yield from robot.execute(PLAY)))

    env.process(proc())
    env.run()
    assert [o.outcome for o in outcomes] == [SUCCESS, SUCCESS]


def test_the_hold_applies_to_the_music_too() -> None:
    env, robot = build(fixed_model(30_000, track_hold_ms=2_000))
    robot.music_sensor.set_noise(ScriptedBursts([(10_000, 11_000), (15_000, 40_000)]), NO_BURSTS)
    out = []

    def proc():
        robot.music.turn_on()
        yield env.timeout(1_000)
        out.append((yield from robot.execute(DANCE)))

    env.process(proc())
    env.run()
    (o,) = out
    assert o.outcome == LOST and o.start_ms + o.duration_ms == 17_000


def _needs_both(model: Model, behaviour: int) -> Model:
    """``model`` with ``behaviour`` needing the user and the music (Table 2 has none such)."""
    bs = list(model.behaviours)
    bs[behaviour] = attrs.evolve(bs[behaviour], needs=frozenset({"user", "music"}))
    return attrs.evolve(model, behaviours=tuple(bs))


def _dance_with_both(robot_noise, hold_ms: int = 2_000):
    """Dance (made to need the user too) from 1 s with Ana home and the music on."""
    env, robot = build(_needs_both(fixed_model(30_000, track_hold_ms=hold_ms), DANCE))
    robot_noise(robot)
    out = []

    def proc():
        robot.music.turn_on()
        yield env.timeout(1_000)
        out.append((yield from robot.execute(DANCE)))

    at(env, 0, robot.on_presence, "ana", True)
    env.process(proc())
    env.run()
    return out[0]


def test_two_sensors_lost_in_each_others_hold_each_judged_on_its_own_length() -> None:
    """The user missed 20–21.5 s, the music 20.5–22 s: neither miss lasts the 2-s hold."""

    def noise(robot):
        robot.user.set_noise(ScriptedBursts([(20_000, 21_500)]), NO_BURSTS)
        robot.music_sensor.set_noise(ScriptedBursts([(20_500, 22_000)]), NO_BURSTS)

    assert _dance_with_both(noise).outcome == SUCCESS


def test_the_second_sensors_long_loss_ends_the_behaviour_at_its_own_hold() -> None:
    """The music lost at 20.5 s for good, during the user's short miss: lost at 22.5 s."""

    def noise(robot):
        robot.user.set_noise(ScriptedBursts([(20_000, 21_500)]), NO_BURSTS)
        robot.music_sensor.set_noise(ScriptedBursts([(20_500, 60_000)]), NO_BURSTS)

    o = _dance_with_both(noise)
    assert o.outcome == LOST and o.start_ms + o.duration_ms == 22_500


def test_an_unneeded_sensors_loss_within_the_hold_does_not_end_the_behaviour() -> None:
    """play_game needs the user only: the music sensor's flicker during the user's short miss
    is not a loss of what it needs."""
    env, robot = build(fixed_model(60_000, track_hold_ms=2_000))
    _miss(robot, 20_000, 21_500)
    robot.music.turn_on()
    robot.music_sensor.set_noise(ScriptedBursts([(20_500, 20_600)]), NO_BURSTS)
    assert play_once(env, robot).outcome == SUCCESS


def test_a_person_coming_within_the_hold_does_not_end_the_behaviour() -> None:
    """Luis comes (and Ana stays) during the detector's short miss: nothing is lost."""
    env, robot = build(fixed_model(60_000, track_hold_ms=2_000))
    _miss(robot, 20_000, 21_500)
    at(env, 20_500, robot.on_presence, "luis", True)
    at(env, 20_700, robot.on_presence, "luis", False)
    assert play_once(env, robot).outcome == SUCCESS


@pytest.mark.parametrize(
    "knobs",
    [
        {"model.track_hold": "0s"},
        {"model.track_hold": "1.5s"},
        {"model.track_hold": "4s", "model.drift_per": "528ms"},
        {"model.drift_per": "333ms", "model.duration_scale": 1.7},
    ],
)
def test_exact_and_tick_integrators_agree_with_the_knobs_d1(knobs: dict) -> None:
    """D-1: the closed-form clock and the tick-by-tick reference give the same run."""
    runs = []
    for integrator in ("exact", "tick"):
        scenario = load_scenario(
            LOCKDOWN, {"duration": "3h", "model.integrator": integrator, **knobs}
        )
        s = summarize(simulation.run(scenario, seed=4))
        s.pop("wall_seconds")
        runs.append((s["actions"], s["failures"], s["wellbeing"], s["learners"]))
    assert runs[0] == runs[1]


def test_the_hold_changes_a_noisy_run_and_zero_is_the_literal_reading() -> None:
    base = load_scenario(LOCKDOWN, {"duration": "6h"})
    zero = load_scenario(LOCKDOWN, {"duration": "6h", "model.track_hold": "0s"})
    held = load_scenario(LOCKDOWN, {"duration": "6h", "model.track_hold": "3s"})
    a, b, c = (summarize(simulation.run(s, seed=1)) for s in (base, zero, held))
    assert a["learners"] == b["learners"]
    lost = {name: s["outcomes"]["lost"] for name, s in (("zero", b), ("held", c))}
    assert lost["held"] < lost["zero"]


# ------------------------------------------------------------------ D-20: the durations scale
@pytest.mark.parametrize("scale", [0.5, 1.0, 2.5])
def test_duration_scale_multiplies_every_drawn_duration(scale: float) -> None:
    model = Model()
    uniform = tuple(
        attrs.evolve(b, duration=Uniform(low_ms=10_000, high_ms=40_000)) for b in model.behaviours
    )
    durations = []
    for factor in (1.0, scale):
        env, robot = build(attrs.evolve(model, behaviours=uniform, duration_scale=factor))
        got = []

        def proc(robot=robot, got=got):
            for _ in range(5):
                got.append((yield from robot.execute(BEHAVIOURS.index("sleep"))).duration_ms)

        env.process(proc())
        env.run()
        durations.append(got)
    unscaled, scaled = durations
    assert len(set(unscaled)) == 5  # real draws, not a constant
    assert scaled == [max(1, round(d * scale)) for d in unscaled]


#: The literal value (MODEL.md's, the base scenario's) of every knob of the wide Fig. 8 search.
LITERAL = {
    "model.drift_per": "0.2s",  # D-18: Table 1's drifts per 0.2-s tick
    "model.track_hold": "0s",  # D-19: any miss ends a behaviour (D-6)
    "model.failure_time": "2s",  # D-6
    "model.stimulus_scale": 100,  # D-2
    "model.duration_scale": 1,  # D-20
    "learners.dyna_q_plus.exploration.dr": -0.002,  # D-9: the printed cooling rate
}


#: The same, in the parameters' units (durations in ms), as a calibration file's ranges are.
LITERAL_NUMBERS = {
    "model.drift_per": 200,
    "model.track_hold": 0,
    "model.failure_time": 2_000,
    "model.stimulus_scale": 100,
    "model.duration_scale": 1,
    "learners.dyna_q_plus.exploration.dr": -0.002,
}


def test_the_wide_search_opens_these_knobs_and_each_range_holds_its_literal_value():
    from minisim.studies.calibration.file import load_calibration

    cal = load_calibration("scenarios/calibrations/lockdown-fig8-wide.toml")
    assert [p.key for p in cal.parameters] == list(LITERAL) == list(LITERAL_NUMBERS)
    for p in cal.parameters:
        assert p.low <= LITERAL_NUMBERS[p.key] <= p.high, p.key


@pytest.mark.slow
def test_each_knob_at_its_literal_value_gives_the_same_trace_bytes(tmp_path) -> None:
    """Setting any of the six to its literal value changes nothing: the same trace, byte for
    byte, as the lockdown house as it is (so a fitted reading differs by its fit alone)."""
    from minisim import runner

    def trace(overrides, name):
        scenario = load_scenario(LOCKDOWN, {"duration": "2h", **overrides})
        path = tmp_path / f"{name}.mcap"
        runner.execute(runner.RunSpec(scenario, 3, trace=path, judge=False))
        return path.read_bytes()

    base = trace({}, "base")
    for i, (key, value) in enumerate(LITERAL.items()):
        assert trace({key: value}, f"knob{i}") == base, key


def test_the_d19_fix_gives_held_scenarios_new_identities_and_keeps_the_others() -> None:
    """A scenario whose runs the fix changed gets a new digest (its cached runs are made again);
    one without a hold keeps its digest, and so its caches."""
    from minisim.runner import keys

    held = load_scenario(LOCKDOWN, {"model.track_hold": "3s"})
    plain = load_scenario(LOCKDOWN)
    saved = keys.REVISIONS
    try:
        now = keys.scenario_digest(held), keys.scenario_digest(plain), keys.world_digest(held)
        keys.REVISIONS = ()
        before = keys.scenario_digest(held), keys.scenario_digest(plain), keys.world_digest(held)
    finally:
        keys.REVISIONS = saved
    assert now[0] != before[0] and now[2] != before[2]  # the held scenario: new identity
    assert now[1] == before[1]  # the plain one: the same
