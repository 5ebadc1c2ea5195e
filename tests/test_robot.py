"""The robot's body in a real SimPy environment: behaviours, needs (D-6), the music player (D-7)."""

from __future__ import annotations

from pathlib import Path

import attrs
import numpy as np
import pytest
import simpy

from minisim import events as ev
from minisim import rng as seeding
from minisim.model import drives as eq
from minisim.model.config import Fixed, Model
from minisim.model.distributions import Exponential, LogNormal, Uniform
from minisim.model.spaces import BEHAVIOURS, STIMULI, encode_state
from minisim.sim.music import MusicPlayer
from minisim.sim.perception import NO_BURSTS, ScriptedBursts
from minisim.sim.robot import FAILED, LOST, SUCCESS, Robot, _sampler

DANCE = BEHAVIOURS.index("dance")
PLAY = BEHAVIOURS.index("play_game")
MUSIC_ON = BEHAVIOURS.index("turn_on_music")
SLEEP = BEHAVIOURS.index("sleep")

ROOT = Path(__file__).resolve().parent.parent


def fixed_model(ms: int = 30_000, **changes) -> Model:
    m = Model(**changes)
    return attrs.evolve(
        m, behaviours=tuple(attrs.evolve(b, duration=Fixed(ms)) for b in m.behaviours)
    )


def build(model: Model):
    env = simpy.Environment()
    records: list = []
    robot = Robot(env, model, seeding.stream(np.random.SeedSequence(0)), ev.Bus([records.append]))
    return env, robot, records


def run_script(env, robot, script):
    """Run ``script`` (a generator using robot.execute) as a process."""
    outcomes = []

    def proc():
        yield from script(outcomes)

    env.process(proc())
    env.run()
    return outcomes


def at(env, t_ms, fn, *args):
    def p():
        yield env.timeout(t_ms - env.now)
        fn(*args)

    env.process(p())


def test_music_player_turns_off_after_exactly_120_s():
    env = simpy.Environment()
    switches = []
    player = MusicPlayer(env, 120_000, True, lambda on: switches.append((env.now, on)))
    at(env, 5_000, player.turn_on)
    env.run(until=1_000_000)
    assert switches == [(5_000, True), (125_000, False)]


def test_turning_music_on_while_on_restarts_the_120_s_d7():
    env = simpy.Environment()
    switches = []
    player = MusicPlayer(env, 120_000, True, lambda on: switches.append((env.now, on)))
    at(env, 0, player.turn_on)
    at(env, 60_000, player.turn_on)
    env.run(until=1_000_000)
    assert switches == [(0, True), (180_000, False)]


def test_without_restart_the_player_keeps_its_end_time():
    env = simpy.Environment()
    switches = []
    player = MusicPlayer(env, 120_000, False, lambda on: switches.append((env.now, on)))
    at(env, 0, player.turn_on)
    at(env, 60_000, player.turn_on)
    env.run(until=1_000_000)
    assert switches == [(0, True), (120_000, False)]


class ProcessPlayer:
    """The player as a SimPy process that sleeps until the end time (what MusicPlayer was): the
    reference for the order of its events among others at the same instants."""

    def __init__(self, env, on_ms, restart, on_change):
        self.env, self.on, self.off_at = env, False, 0
        self._on_ms, self._restart, self._on_change = on_ms, restart, on_change
        self._timer = None

    def turn_on(self):
        if self.on:
            if self._restart:
                self.off_at = self.env.now + self._on_ms
            return
        self.on = True
        self.off_at = self.env.now + self._on_ms
        self._on_change(True)
        if self._timer is None or not self._timer.is_alive:
            self._timer = self.env.process(self._auto_off())

    def _auto_off(self):
        while self.env.now < self.off_at:
            yield self.env.timeout(self.off_at - self.env.now)
        self.on = False
        self._on_change(False)


@pytest.mark.parametrize("restart", [True, False])
def test_the_player_switches_off_among_tied_events_as_a_sleeping_process_would(restart):
    def world(make):
        env = simpy.Environment()
        log = []
        player = make(env, 120_000, restart, lambda on: log.append((env.now, "switch", on)))

        def user(delays):
            # Turns the music on, then waits: some waits end exactly when the music goes off,
            # queued before, at and after the player's own wake-ups.
            for d in delays:
                player.turn_on()
                yield env.timeout(d)
                log.append((env.now, "woke", d))
                yield env.timeout(0)
                log.append((env.now, "woke", 0))

        env.process(user([120_000, 60_000, 60_000, 120_000, 1, 119_999, 240_000]))
        env.process(user([60_000, 180_000, 3, 120_000]))
        env.process(user([900_000, 120_000, 500_000, 120_000, 120_000]))
        env.run(until=4_000_000)
        return log

    reference = world(ProcessPlayer)
    assert world(MusicPlayer) == reference
    assert sum(1 for x in reference if x[1] == "switch") >= 4


def test_dance_fails_with_the_music_off():
    model = fixed_model()
    env, robot, _ = build(model)

    def script(out):
        out.append((yield from robot.execute(DANCE)))

    (o,) = run_script(env, robot, script)
    assert o.outcome == FAILED
    assert o.duration_ms == model.failure_ms  # D-6: a short failed attempt, no effects
    # Only the drift acted: boredom rose 0.3 per tick for 10 ticks.
    assert o.after[1] - o.before[1] == pytest.approx(0.3 * model.failure_ms / model.tick_ms)


def test_dance_succeeds_after_turning_the_music_on_and_music_stops_120_s_later():
    model = fixed_model(30_000)
    env, robot, records = build(model)

    def script(out):
        out.append((yield from robot.execute(MUSIC_ON)))
        out.append((yield from robot.execute(DANCE)))

    on, dance = run_script(env, robot, script)
    assert (on.outcome, dance.outcome) == (SUCCESS, SUCCESS)
    music = [(r.t_ms, r.on) for r in records if isinstance(r, ev.Music)]
    assert music == [(30_000, True), (150_000, False)]
    # Dancing: boredom -0.5 + 0.3 drift per tick (D-4 add) over 150 ticks, from a positive level.
    assert dance.after[1] < dance.before[1]


def test_dance_is_lost_when_the_music_turns_itself_off_mid_way():
    model = fixed_model(100_000)
    env, robot, _ = build(model)

    def script(out):
        out.append((yield from robot.execute(MUSIC_ON)))  # music on at 100 s, off at 220 s
        out.append((yield from robot.execute(DANCE)))  # 100 s -> would end at 200 s
        out.append((yield from robot.execute(DANCE)))  # 200 s -> lost at 220 s

    _, first, second = run_script(env, robot, script)
    assert first.outcome == SUCCESS
    assert second.outcome == LOST
    assert second.start_ms == 200_000 and second.duration_ms == 20_000


def test_play_is_lost_when_the_user_leaves_mid_way_and_its_effects_stay():
    model = fixed_model(60_000)
    env, robot, records = build(model)
    at(env, 0, robot.on_presence, "ana", True)
    at(env, 41_000, robot.on_presence, "ana", False)

    def script(out):
        yield env.timeout(10_000)  # let the user stimulus be perceived
        out.append((yield from robot.execute(PLAY)))

    (o,) = run_script(env, robot, script)
    assert o.outcome == LOST
    assert o.duration_ms == 31_000
    # Effects applied until the loss stay applied: social rose (deficit fell) by
    # (0.2 effect - 0.2 drift) = 0 per tick; tiredness rose by (0.2 + 0.1) per tick for 155 ticks.
    assert o.after[0] - o.before[0] == pytest.approx(0.3 * 155)


def test_play_fails_when_the_user_is_a_false_detection():
    # D-6: the user must be truly present and perceived.
    env, robot, _ = build(fixed_model())
    robot.user.set_noise(NO_BURSTS, ScriptedBursts([(0, 10**9)]))

    def script(out):
        yield env.timeout(1_000)
        out.append((robot.user.perceived, robot.present))
        out.append((yield from robot.execute(PLAY)))

    seen, o = run_script(env, robot, script)
    assert seen == (True, 0)  # a ghost: perceived, nobody there
    assert o.outcome == FAILED


def test_play_fails_when_a_present_user_is_missed():
    env, robot, _ = build(fixed_model())
    at(env, 0, robot.on_presence, "ana", True)
    robot.user.set_noise(ScriptedBursts([(0, 10**9)]), NO_BURSTS)

    def script(out):
        yield env.timeout(1_000)
        out.append((yield from robot.execute(PLAY)))

    (o,) = run_script(env, robot, script)
    assert o.outcome == FAILED


def test_a_perception_dropout_mid_game_loses_it():
    env, robot, _ = build(fixed_model(60_000))
    at(env, 0, robot.on_presence, "ana", True)
    robot.user.set_noise(ScriptedBursts([(20_000, 10**9)]), NO_BURSTS)

    def script(out):
        yield env.timeout(1_000)
        out.append((yield from robot.execute(PLAY)))

    (o,) = run_script(env, robot, script)
    assert o.outcome == LOST and o.duration_ms == 19_000


def _sleep_once(robot):
    def script(out):
        out.append((yield from robot.execute(SLEEP)))

    return script


def test_replace_reading_changes_the_rates_d4():
    for mode, expected in (("add", -0.4), ("replace", -0.5)):
        env, robot, _ = build(fixed_model(10_000, effects=mode))
        robot.clock.values[0] = 50_000_000  # tiredness 50 so nothing clips
        (o,) = run_script(env, robot, _sleep_once(robot))
        assert o.after[0] - o.before[0] == pytest.approx(expected * 50)


def test_drift_per_second_reading_d16():
    env, robot, _ = build(fixed_model(10_000, drift_per_ms=1000))

    def script(out):
        yield env.timeout(10_000)
        out.append(robot.values())

    (v,) = run_script(env, robot, script)
    # 50 ticks of 0.1/s * 0.2 s = 1.0 tiredness.
    assert v[0] == pytest.approx(1.0)


def test_stimulus_rises_2_per_tick_while_perceived_and_falls_1_while_not():
    env, robot, _ = build(fixed_model())
    at(env, 0, robot.on_presence, "ana", True)
    at(env, 4_000, robot.on_presence, "ana", False)

    def script(out):
        yield env.timeout(4_000)
        out.append(robot.values()[4])
        yield env.timeout(2_000)
        out.append(robot.values()[4])

    assert run_script(env, robot, script) == [pytest.approx(40.0), pytest.approx(30.0)]


def test_an_event_on_a_tick_acts_from_the_next_tick():
    # The tick at t is applied before events at t (minisim.sim.clock): a user arriving at 1000 ms
    # (tick 5) first raises the intensity at tick 6.
    env, robot, _ = build(fixed_model())
    at(env, 1_000, robot.on_presence, "ana", True)

    def script(out):
        yield env.timeout(1_000)
        out.append(robot.values()[4])
        yield env.timeout(200)
        out.append(robot.values()[4])

    assert run_script(env, robot, script) == [0.0, pytest.approx(2.0)]


@pytest.mark.parametrize(
    "distribution",
    [
        LogNormal(median_ms=54_000, sigma=0.3),
        LogNormal(median_ms=1, sigma=3.0),  # many draws round to the 1 ms floor
        Uniform(low_ms=5_000, high_ms=20_000),
        Uniform(low_ms=0, high_ms=1),
        Fixed(30_000),
        Exponential(mean_ms=2_000),
    ],
)
def test_the_robots_duration_draws_are_the_distributions_own(distribution):
    a = seeding.stream(np.random.SeedSequence(7))
    b = seeding.stream(np.random.SeedSequence(7))
    draw = _sampler(distribution, b)
    # Past a block boundary of the stream (1024 variates), interleaved with other draws.
    for i in range(3_000):
        assert draw() == distribution.sample(a), i
        if i % 7 == 0:
            assert a.uniform() == b.uniform()


@pytest.mark.parametrize("rule", ["threshold", "hysteresis"])
def test_the_robots_decisions_are_drives_dominant_of_eq_7(rule):
    """decide_dominant / decide_state against drives.motivations and drives.dominant, over many
    states of drives and stimuli (ties included: the deficits move in steps of 0.1)."""
    model = Model(dominance=rule)
    rng = np.random.default_rng(3)
    env, robot, _ = build(model)
    boosts = [tuple(STIMULI.index(k) for k in d.stimuli) for d in model.drives]
    previous = None
    for _ in range(2_000):
        values = [round(float(x), 1) for x in rng.choice([0, 10, 20, 35, 50, 80, 100], 6)]
        robot.clock.values[:] = [round(x * 1_000_000) for x in values]
        robot._deficits_tick = -1  # the values were set from outside: no cached deficits
        robot.user.perceived, robot.music_sensor.perceived = (
            bool(x) for x in rng.integers(2, size=2)
        )
        deficits = [abs(x - d.ideal) for x, d in zip(values[:4], model.drives, strict=True)]
        motivations = eq.motivations(deficits, values[4:], boosts, model.stimulus_scale)
        expected = eq.dominant(motivations, model.dominance_threshold, previous, rule)
        if expected is None:
            assert robot.decide_dominant() is None
            continue
        state = robot.decide_state()
        assert robot.last_motivations == motivations
        assert robot.dominant_motivation == expected
        assert state == robot.perceived_state()
        assert state == encode_state(expected, robot.user.perceived, robot.music_sensor.perceived)
        previous = expected


@pytest.mark.parametrize("need_rule", ["present_and_perceived", "perceived"])
def test_a_running_behaviour_is_lost_exactly_when_its_needs_are_not_met(need_rule):
    """_check_needs (which inlines needs_met) against needs_met, over every behaviour and every
    combination of what is perceived and what is true (D-6)."""
    import itertools

    env, robot, _ = build(Model(need_rule=need_rule))
    lost = []
    robot._lose = lambda: lost.append(1)
    for b, user, music, present, on in itertools.product(
        range(len(BEHAVIOURS)), *[(False, True)] * 4
    ):
        robot.running, robot._losing = b, False
        robot.user.perceived, robot.music_sensor.perceived = user, music
        robot.present, robot.music.on = int(present), on
        lost.clear()
        robot._check_needs()
        assert bool(lost) == (not robot.needs_met(b)), (b, user, music, present, on)
    robot.running = None
    robot._check_needs()
    assert not lost


def test_failed_attempts_ended_inline_change_no_result_and_no_trace_byte(tmp_path, monkeypatch):
    """A fixed policy choosing a behaviour whose needs are missing fails again and again;
    those attempts are ended without their wake-ups (Robot.begin, inline_failure) whenever
    nothing else comes first. With that switched off (every attempt queued, the reference
    path) the run's figures and its trace are the same, bit for bit."""
    import hashlib

    import minisim.sim.robot as robot_module
    from minisim import runner
    from minisim.runner.policy_value import evaluation_scenario
    from minisim.scenario import load_scenario
    from minisim.sim import simpy_fast

    scenario = load_scenario(ROOT / "scenarios" / "lockdown-house-calibrated.toml")
    scenario = attrs.evolve(scenario, duration_ms=6 * 3_600_000)
    # play and talk in every state: they need the user, who is often away
    scenario = evaluation_scenario(scenario, [(3, 7, 1, 7, 5, 5, 6, 7, 1, 5, 1, 3, 3, 3, 6, 5)])
    taken = []

    def counting(env, delay):
        ok = simpy_fast.comes_next(env, delay)
        taken.append(ok)
        return ok

    def run(name):
        (tmp_path / name).mkdir()
        trace = tmp_path / name / "run.mcap"
        out = runner.execute(runner.RunSpec(scenario, 4, trace=trace))
        summary = {k: v for k, v in out.summary.items() if k != "wall_seconds"}
        return summary, hashlib.sha256(trace.read_bytes()).hexdigest()

    monkeypatch.setattr(robot_module, "comes_next", counting)
    inline = run("inline")
    monkeypatch.setattr(robot_module, "comes_next", lambda env, delay: False)
    reference = run("reference")
    assert sum(taken) > 1_000  # the shortcut was taken, often
    assert inline == reference
