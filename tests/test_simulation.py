"""Whole runs: D-1 equivalence of the integrators, determinism, slicing and interruption, sinks,
subscribers and lazy samples, and what decides when and which learners step."""

from __future__ import annotations

import collections

import attrs
import pytest
from conftest import household_scenario, with_model
from simulation_helpers import _collect

from minisim import events as ev
from minisim.model.config import DAY, HOUR, Learning
from minisim.runner.summary import summarize
from minisim.sim import simulation


def _trajectory_columns(result, robot="robot"):
    t = result.robots[robot].trajectory
    return (t.t_ms, t.state, t.action, t.outcome, t.reward, t.duration_ms, t.q_after)


@pytest.mark.slow
def test_exact_and_tick_integrators_agree_at_every_decision_point_over_a_day():
    # D-1: all processes active (scripted and Poisson people, noise on both sensors, music,
    # variable durations). Fixed point makes the agreement exact, not approximate.
    scenario = household_scenario(duration_ms=DAY)
    exact, exact_records = _collect(with_model(scenario, integrator="exact"), 3)
    tick, tick_records = _collect(with_model(scenario, integrator="tick"), 3)
    steps = [r for r in exact_records if isinstance(r, ev.BehaviourEnded)]
    assert len(steps) > 1000
    assert steps == [r for r in tick_records if isinstance(r, ev.BehaviourEnded)]
    assert _trajectory_columns(exact) == _trajectory_columns(tick)
    drives_exact = [r for r in exact_records if isinstance(r, ev.Drives)]
    assert drives_exact == [r for r in tick_records if isinstance(r, ev.Drives)]
    samples = exact.robots["robot"].trajectory.sample_wellbeing
    assert samples == tick.robots["robot"].trajectory.sample_wellbeing
    # The day exercised what it should: people came, music played, perception erred.
    kinds = {type(r) for r in exact_records}
    assert {ev.Presence, ev.Music, ev.Perception} <= kinds
    assert any(r.error == "miss" for r in exact_records if isinstance(r, ev.Perception))
    assert any(r.error == "false" for r in exact_records if isinstance(r, ev.Perception))
    assert "lost" in exact.robots["robot"].trajectory.outcome


def _without_wall(summary):
    return {k: v for k, v in summary.items() if k != "wall_seconds"}


def test_same_seed_gives_the_same_summary_and_records():
    scenario = household_scenario(duration_ms=12 * HOUR)
    a, ra = _collect(scenario, 11)
    b, rb = _collect(scenario, 11)
    assert _without_wall(summarize(a)) == _without_wall(summarize(b))
    assert ra == rb


def test_different_seeds_give_different_runs():
    scenario = household_scenario(duration_ms=12 * HOUR)
    a = simulation.run(scenario, 1, keep_steps=True)
    b = simulation.run(scenario, 2, keep_steps=True)
    assert _trajectory_columns(a) != _trajectory_columns(b)


def test_shared_mode_learners_all_learn_from_every_step():
    result = simulation.run(household_scenario(duration_ms=6 * HOUR), 4)
    robot = result.robots["robot"]
    n = robot.tally.actions
    assert n > 100
    assert all(lr.real_updates == n for lr in robot.learners.values())
    assert robot.learners["dyna_q_plus"].planning_updates > 0
    assert robot.learners["q_learning"].planning_updates == 0


def test_slicing_does_not_change_the_results(monkeypatch):
    scenario = household_scenario(duration_ms=6 * HOUR)
    a = simulation.run(scenario, 8, keep_steps=True)
    monkeypatch.setattr(simulation, "SLICE_MS", 7 * 60_000 + 3)
    b = simulation.run(scenario, 8, keep_steps=True)
    assert _trajectory_columns(a) == _trajectory_columns(b)


class _Sink:
    """A subscriber that takes its records through a list's ``append`` (the bus's ``sink``)
    and notes each slice end with how many records it had then."""

    def __init__(self, slice_ms):
        self.records, self.ends, self.slice_ms = [], [], slice_ms
        self.sink = self.records.append

    def __call__(self, record):
        raise AssertionError("the bus calls the sink, not the subscriber")

    def slice_ended(self, t_ms):
        self.ends.append((t_ms, len(self.records)))


@pytest.mark.parametrize("mode", ["shared", "twins"])
def test_a_sink_takes_every_record_and_hears_every_slice_end(mode):
    scenario = household_scenario(duration_ms=6 * HOUR)
    plain = []
    sink = _Sink(25 * 60_000)  # shorter slices than SLICE_MS: it asks for them
    a = simulation.run(scenario, 4, mode=mode, subscribers=[plain.append, sink], keep_steps=True)
    assert len(plain) > 1000 and sink.records == plain
    assert [t for t, _ in sink.ends] == [*range(25 * 60_000, 6 * HOUR, 25 * 60_000), 6 * HOUR]
    # Every record up to a slice's end is in when it ends (SimPy runs until, not at, the end).
    for t, n in sink.ends[:-1]:
        assert max(r.t_ms for r in plain[:n]) < t <= min(r.t_ms for r in plain[n:])
    b = simulation.run(scenario, 4, mode=mode, keep_steps=True)
    name = next(iter(a.robots))
    assert _trajectory_columns(a, name) == _trajectory_columns(b, name)


def _samples_and_tally(result):
    out = {}
    for name, robot in result.robots.items():
        t, tally = robot.trajectory, robot.tally
        out[name] = (
            t.sample_t_ms,
            t.sample_wellbeing,
            tally.window_means(result.sim_ms),
            tally.value(tally.warmup_ms, result.sim_ms),
            tally.hourly.series(result.sim_ms),
        )
    return out


@pytest.mark.parametrize(
    ("mode", "sample_ms", "slice_ms", "stops"),
    [
        ("shared", 60_000, None, None),
        ("twins", 7 * 60_000 + 100, 13 * 60_000 + 7, None),  # samples off the tick grid too
        ("shared", 1_000, 45 * 60_000, 3),  # a stop request: samples end at that slice
        ("shared", 60_000, 60_000, None),  # slices ending on sample instants
    ],
)
def test_lazy_samples_are_the_sampler_processs(monkeypatch, mode, sample_ms, slice_ms, stops):
    """Without subscribers the samples are computed when the clock moves (no sampler process):
    the same samples, values and figures as the process gives (a subscriber keeps it)."""
    scenario = household_scenario(duration_ms=7 * HOUR)
    scenario = attrs.evolve(
        scenario, metrics=attrs.evolve(scenario.metrics, sample_ms=sample_ms, window_ms=HOUR)
    )
    if slice_ms is not None:
        monkeypatch.setattr(simulation, "SLICE_MS", slice_ms)

    def run(**kw):
        calls = []

        def stop():
            calls.append(1)
            return stops is not None and len(calls) > stops

        return simulation.run(scenario, 5, mode=mode, keep_steps=True, should_stop=stop, **kw)

    lazy = run()
    with_process = run(subscribers=[lambda record: None])
    assert lazy.sim_ms == with_process.sim_ms
    assert _samples_and_tally(lazy) == _samples_and_tally(with_process)
    assert _trajectory_columns(lazy, next(iter(lazy.robots))) == _trajectory_columns(
        with_process, next(iter(lazy.robots))
    )
    (t_ms, *_), *_ = _samples_and_tally(lazy).values()
    assert t_ms == list(range(0, lazy.sim_ms, sample_ms))


class _Recorder(list):
    """A subscriber that keeps every record it takes; ``ignores`` as :meth:`ev.Bus.wants` reads."""

    def __init__(self, ignores=()):
        super().__init__()
        self.ignores = frozenset(ignores)

    def __call__(self, record):
        self.append(record)


def test_a_subscriber_that_ignores_samples_hears_the_rest_of_the_same_run():
    """A subscriber that ignores Sample records (the trace writer) gets lazy samples: the same
    samples, tally and steps as with the sampler process or without subscribers (the drives'
    last record, at the run's end, adds no sample), and every other record as before."""
    scenario = household_scenario(duration_ms=6 * HOUR)
    everything, blind = _Recorder(), _Recorder(ignores={ev.Sample})
    with_process = simulation.run(scenario, 2, keep_steps=True, subscribers=[everything])
    lazy = simulation.run(scenario, 2, keep_steps=True, subscribers=[blind])
    unheard = simulation.run(scenario, 2, keep_steps=True)
    assert _samples_and_tally(lazy) == _samples_and_tally(with_process)
    assert _samples_and_tally(lazy) == _samples_and_tally(unheard)
    assert _trajectory_columns(lazy) == _trajectory_columns(with_process)
    samples = [r for r in everything if type(r) is ev.Sample]
    assert len(samples) == 6 * HOUR // scenario.metrics.sample_ms
    assert list(blind) == [r for r in everything if type(r) is not ev.Sample]


@pytest.mark.slow
@pytest.mark.parametrize("rule", ["threshold", "hysteresis"])
def test_conclude_is_finish_then_decide_state(monkeypatch, rule):
    """The learner's step end (Robot.conclude) is finish() and decide_state() in one: a day run
    with it and with the two gives the same steps, samples and records."""
    from minisim.sim.robot import Robot

    scenario = with_model(household_scenario(duration_ms=DAY), dominance=rule)
    fused, fused_records = _collect(scenario, 4)

    def reference(self, then_begin=False):  # reports the idle rates at once, as finish() does
        o = self.finish()
        return o.outcome, o.duration_ms, o.before, o.after, self.decide_state()

    monkeypatch.setattr(Robot, "conclude", reference)
    plain, plain_records = _collect(scenario, 4)
    assert _trajectory_columns(fused) == _trajectory_columns(plain)
    assert _drive_path(fused_records) == _drive_path(plain_records)
    assert _without_drives(fused_records) == _without_drives(plain_records)
    # conclude(then_begin=True) leaves the idle rates to begin(): at the end of a behaviour that
    # ran, one record fewer when the next one runs too (a failing one reports them itself).
    plain_n, fused_n = (
        _drive_records_per_instant(plain_records),
        _drive_records_per_instant(fused_records),
    )
    assert plain_n.keys() == fused_n.keys()
    assert all(plain_n[k] - fused_n[k] in (0, 1) for k in plain_n)
    ran = sum(isinstance(r, ev.BehaviourEnded) and r.outcome != "failed" for r in plain_records)
    assert ran / 2 < sum(plain_n.values()) - sum(fused_n.values()) <= ran
    assert "lost" in fused.robots["robot"].trajectory.outcome
    assert "failed" in fused.robots["robot"].trajectory.outcome


def _drive_records_per_instant(records):
    return collections.Counter((r.robot, r.t_ms) for r in records if isinstance(r, ev.Drives))


def _drive_path(records):
    """Each instant's drive record as a subscriber keeps it: the values there and the rates
    from there on (a later record at the same instant replaces the rates; the values agree)."""
    path = {}
    for r in records:
        if isinstance(r, ev.Drives):
            key = (r.robot, r.t_ms)
            assert key not in path or path[key][0] == r.values_fp
            path[key] = (r.values_fp, r.rates_fp)
    return path


def _without_drives(records):
    return [r for r in records if not isinstance(r, ev.Drives)]


def test_a_lazy_run_has_no_sampler_process():
    sim = simulation.Simulation(household_scenario(duration_ms=HOUR), 0)
    assert [w.lazy_samples for w in sim.worlds.values()] == [True]
    traced = simulation.Simulation(household_scenario(duration_ms=HOUR), 0, subscribers=[print])
    assert [w.lazy_samples for w in traced.worlds.values()] == [False]
    ignoring = _Recorder(ignores={ev.Sample})
    blind = simulation.Simulation(household_scenario(duration_ms=HOUR), 0, subscribers=[ignoring])
    assert [w.lazy_samples for w in blind.worlds.values()] == [True]
    both = simulation.Simulation(
        household_scenario(duration_ms=HOUR), 0, subscribers=[ignoring, print]
    )
    assert [w.lazy_samples for w in both.worlds.values()] == [False]
    tick = simulation.Simulation(
        with_model(household_scenario(duration_ms=HOUR), integrator="tick"), 0
    )
    assert [w.lazy_samples for w in tick.worlds.values()] == [False]


def test_a_stop_request_ends_the_run_early_and_keeps_what_was_done():
    scenario = household_scenario(duration_ms=DAY)
    calls = []

    def stop():
        calls.append(1)
        return len(calls) > 3

    result = simulation.run(scenario, 1, should_stop=stop, keep_steps=True)
    assert result.interrupted
    assert result.sim_ms == 3 * simulation.SLICE_MS
    assert len(result.robots["robot"].trajectory) > 0
    assert max(result.robots["robot"].trajectory.t_ms) <= result.sim_ms


def test_no_learning_step_before_a_motivation_passes_the_threshold():
    # D-3: with no stimulus, boredom and knowledge deficits grow 0.3 per tick and first pass 20
    # at tick 67 (20.1 > 20): the first behaviour starts at 13.4 s.
    scenario = household_scenario(duration_ms=HOUR, people=())
    _, records = _collect(scenario, 0)
    first = next(r for r in records if isinstance(r, ev.BehaviourStarted))
    assert first.t_ms == 67 * 200
    # Play and learn tie; the tie breaks to play (Rest, Play, Socialise, Learn).
    assert first.state >> 2 == 1


def test_unknown_mode_is_an_error():
    with pytest.raises(ValueError, match="mode"):
        simulation.run(household_scenario(duration_ms=HOUR), 0, mode="triplets")


def test_learning_config_decides_which_learners_run():
    scenario = household_scenario(duration_ms=HOUR)
    only_two = attrs.evolve(
        scenario,
        learning=Learning(learners=scenario.learning.learners[1:], acting="q_lambda"),
    )
    result = simulation.run(only_two, 0)
    assert set(result.robots["robot"].learners) == {"q_lambda", "dyna_q_plus"}


def test_advancing_in_pieces_is_the_same_run_as_running_to_the_end():
    """The robustness study stops a run at its checkpoints to read the learners: the stops
    must not change the run."""
    scenario = household_scenario(duration_ms=6 * HOUR)
    whole = simulation.run(scenario, 8, keep_steps=True)
    sim = simulation.Simulation(scenario, 8, keep_steps=True)
    for until in (HOUR + 17, 2 * HOUR, 5 * HOUR, 9 * HOUR):
        sim.advance(until)
        assert sim.done_ms == min(until, 6 * HOUR)
    sim.finish()
    assert _trajectory_columns(sim.result()) == _trajectory_columns(whole)


def test_the_time_per_perceived_state_adds_up_to_the_time_in_behaviours():
    result = simulation.run(household_scenario(duration_ms=6 * HOUR), 8, keep_steps=True)
    robot = result.robots["robot"]
    t = robot.trajectory
    by_state = collections.Counter()
    for s, d in zip(t.state, t.duration_ms, strict=True):
        by_state[s] += d
    assert robot.tally.state_ms == [by_state[s] for s in range(16)]
    assert sum(1 for ms in robot.tally.state_ms if ms > 0) >= 2
