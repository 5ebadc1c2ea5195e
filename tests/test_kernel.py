"""The compiled fixed-policy loop (minisim/sim/kernel) against the SimPy path: the same value
figures and asked states, to the bit, on every bundled scenario and on settings that exercise
each rule (D-3, D-6, D-7, D-19, D-20, D-27, Eq. 9's variants, perception on both sensors)."""

from __future__ import annotations

from pathlib import Path

import attrs
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from minisim.model.config import DAY, HOUR, MINUTE, NoiseWindow, Person, SensorNoise
from minisim.model.spaces import N_ACTIONS, N_STATES, PAPER_POLICY
from minisim.runner import engine
from minisim.runner import policy_value as pv
from minisim.scenario import load_scenario
from minisim.sim import kernel

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = sorted((ROOT / "scenarios").glob("*.toml"))
LOCKDOWN = ROOT / "scenarios/lockdown-house.toml"
POLICIES = [PAPER_POLICY, (0,) * 16, (5,) * 16, (7,) * 16, tuple(i % N_ACTIONS for i in range(16))]


def both(scenario, seed, policy, warmup_ms=None):
    """(SimPy's figures and asked mask, the kernel's) for one policy on one household."""
    values, asked = pv.simpy_runs(pv.evaluation_scenario(scenario, [policy]), seed, warmup_ms)
    return (values["policy0"], asked["policy0"]), kernel.fixed_run(
        scenario, seed, policy, warmup_ms
    )


@pytest.mark.parametrize("seed", [0, 3])
@pytest.mark.parametrize("policy", POLICIES[:3])
def test_lockdown_house_bit_for_bit(seed, policy):
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=12 * HOUR)
    reference, fast = both(scenario, seed, policy)
    assert fast == reference
    assert fast[0]["steps"] > 100 and fast[0]["wellbeing"] is not None


@pytest.mark.slow
@pytest.mark.parametrize("path", SCENARIOS, ids=[p.stem for p in SCENARIOS])
def test_every_bundled_scenario_bit_for_bit(path):
    scenario = load_scenario(path)
    assert kernel.unsupported(scenario) is None
    scenario = attrs.evolve(scenario, duration_ms=min(scenario.duration_ms, 2 * DAY))
    for seed in (0, 1):
        for policy in POLICIES:
            reference, fast = both(scenario, seed, policy)
            assert fast == reference, (path.stem, seed, policy)


def _noise(draw) -> SensorNoise:
    rate = st.sampled_from([0.0, 0.01, 0.1, 0.4])
    length = st.sampled_from([500, 3000, 20_000])
    windows = ()
    if draw(st.booleans()):
        start = draw(st.integers(0, 23))  # a window as the loader makes one: under a day
        windows = (
            NoiseWindow(
                start_ms=start * HOUR,
                end_ms=(start + draw(st.integers(1, 23))) * HOUR,
                miss_rate=draw(rate),
                miss_ms=draw(length),
                false_rate=draw(rate),
                false_ms=draw(length),
            ),
        )
    return SensorNoise(
        miss_rate=draw(rate),
        miss_ms=draw(length),
        false_rate=draw(rate),
        false_ms=draw(length),
        by_time=windows,
    )


@st.composite
def worlds(draw):
    scenario = load_scenario(LOCKDOWN)
    model = attrs.evolve(
        scenario.model,
        track_hold_ms=draw(st.sampled_from([0, 0, 1500, 8000])),  # D-19
        dominance=draw(st.sampled_from(["threshold", "hysteresis"])),  # D-3
        dominance_threshold=draw(st.sampled_from([5.0, 20.0, 40.0])),
        need_rule=draw(st.sampled_from(["present_and_perceived", "perceived"])),  # D-6
        reward_deficits=draw(st.sampled_from(["all", "rest"])),  # D-8
        failure_ms=draw(st.sampled_from([200, 2000, 30_000])),  # D-6
        music_restart=draw(st.booleans()),  # D-7
        music_on_ms=draw(st.sampled_from([20_000, 120_000])),
        duration_scale=draw(st.sampled_from([1.0, 0.5, 2.37])),  # D-20
        stimulus_scale=draw(st.sampled_from([1.0, 100.0, 333.0])),  # D-2
        drift_per_ms=draw(st.sampled_from([None, 1000])),  # D-16
        effects=draw(st.sampled_from(["add", "replace"])),  # D-4
    )
    perception = attrs.evolve(scenario.perception, user=_noise(draw), music=_noise(draw))
    policy = tuple(draw(st.lists(st.integers(0, N_ACTIONS - 1), min_size=16, max_size=16)))
    scenario = attrs.evolve(
        scenario,
        model=model,
        perception=perception,
        duration_ms=draw(st.sampled_from([3 * HOUR, 8 * HOUR])),
        start_day=draw(st.sampled_from(["fixed", "by_seed"])),  # D-30
    )
    return scenario, draw(st.integers(0, 2**32)), policy, draw(st.sampled_from([0, 10 * MINUTE]))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_every_rule_bit_for_bit(world):
    scenario, seed, policy, warmup = world
    reference, fast = both(scenario, seed, policy, warmup)
    assert fast == reference


def test_what_the_loop_does_not_run_falls_back_to_simpy():
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=2 * HOUR)
    tick = attrs.evolve(scenario, model=attrs.evolve(scenario.model, integrator="tick"))
    assert "tick integrator" in kernel.unsupported(tick)
    person = attrs.evolve(scenario.people[0], perception=(0.2, 4000))  # D-28
    own_misses = attrs.evolve(scenario, people=(person, *scenario.people[1:]))
    assert "misses of their own" in kernel.unsupported(own_misses)
    for world in (tick, own_misses):
        with pytest.raises(ValueError, match="does not run"):
            kernel.fixed_run(world, 0, PAPER_POLICY)
        evaluation = pv.evaluation_scenario(world, [PAPER_POLICY])
        assert pv.robot_runs(evaluation, 0, engine="kernel") == pv.simpy_runs(evaluation, 0)
    # A learner is no fixed agent: SimPy runs it.
    learning = attrs.evolve(scenario.learning, mode="twins")
    learners = attrs.evolve(scenario, learning=learning)
    assert pv.robot_runs(learners, 0, engine="kernel")[1] == {
        lid: None for lid, _ in scenario.learning.learners
    }


def test_random_agents_bit_for_bit():
    """D-22's random agent draws from its own learner stream, named by its place in the run:
    two of them in one run choose differently, each as SimPy's does."""
    scenario = attrs.evolve(
        load_scenario(ROOT / "scenarios/noisy-perception.toml"), duration_ms=6 * HOUR
    )
    evaluation = pv.evaluation_scenario(scenario, [pv.RANDOM, PAPER_POLICY, pv.RANDOM])
    for seed in (0, 5):
        fast = pv.robot_runs(evaluation, seed, engine="kernel")
        assert fast == pv.simpy_runs(evaluation, seed)
        assert fast[1]["policy0"] is None and fast[1]["policy1"] is not None
        assert fast[0]["policy0"] != fast[0]["policy2"]


def test_a_full_event_queue_falls_back_to_simpy(monkeypatch):
    from minisim.sim.kernel import fixed

    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=2 * HOUR)
    monkeypatch.setattr(fixed, "HEAP", 2)  # three people start at once: more than two events
    with pytest.raises(kernel.HeapOverflow):
        kernel.fixed_run(scenario, 0, PAPER_POLICY)
    evaluation = pv.evaluation_scenario(scenario, [PAPER_POLICY])
    assert pv.robot_runs(evaluation, 0, engine="kernel") == pv.simpy_runs(evaluation, 0)


def test_engine_choice(monkeypatch):
    monkeypatch.delenv(engine.ENGINE_VARIABLE, raising=False)
    assert engine.use_kernel("kernel") and not engine.use_kernel("simpy")
    monkeypatch.setenv(engine.ENGINE_VARIABLE, "simpy")
    assert not engine.use_kernel("kernel")
    monkeypatch.setenv(engine.ENGINE_VARIABLE, "fast")
    with pytest.raises(ValueError, match="MINISIM_ENGINE='fast': expected one of"):
        engine.use_kernel()


def test_a_person_without_visits_and_a_house_without_people():
    base = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=3 * HOUR)
    nobody = attrs.evolve(base, people=())
    reference, fast = both(nobody, 2, PAPER_POLICY)
    assert fast == reference
    away = attrs.evolve(base.people[0], away=((base.start.date(), base.start.date()),))
    reference, fast = both(attrs.evolve(base, people=(away,)), 2, PAPER_POLICY)
    assert fast == reference
    assert isinstance(away, Person)


def test_asked_states_are_a_mask_of_the_states_met():
    scenario = attrs.evolve(load_scenario(LOCKDOWN), duration_ms=HOUR)
    runs = [kernel.fixed_run(scenario, seed, PAPER_POLICY, 0) for seed in range(10)]
    assert all(0 < asked < 1 << N_STATES for _, asked in runs)
    # A policy changed only in a state it was never asked in lives the same run.
    seed, (figures, asked) = next((i, r) for i, r in enumerate(runs) if r[1] != (1 << 16) - 1)
    never = next(s for s in range(N_STATES) if not asked >> s & 1)
    other = list(PAPER_POLICY)
    other[never] = (other[never] + 1) % N_ACTIONS
    assert kernel.fixed_run(scenario, seed, tuple(other), 0) == (figures, asked)
    # ... and one changed in a state it was asked in acts otherwise.
    asked_state = next(s for s in range(N_STATES) if asked >> s & 1)
    other = list(PAPER_POLICY)
    other[asked_state] = (other[asked_state] + 1) % N_ACTIONS
    assert kernel.fixed_run(scenario, seed, tuple(other), 0)[0] != figures


def _worker_choice() -> bool:
    return engine.use_kernel()


def test_auto_uses_the_loop_in_workers_and_where_it_is_loaded(monkeypatch):
    import concurrent.futures as cf
    import multiprocessing as mp
    import subprocess
    import sys

    monkeypatch.delenv(engine.ENGINE_VARIABLE, raising=False)
    with cf.ProcessPoolExecutor(1, mp_context=mp.get_context("spawn")) as pool:
        assert pool.submit(_worker_choice).result() is True
    code = (
        "from minisim.runner import engine; print(engine.use_kernel()); engine.prepare(100); "
        "print(engine.use_kernel())"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "True"]  # a command's own process: not until it pays


@pytest.mark.parametrize("command", [["evaluate", "--policy", "paper", "--seeds", "2"], ["run"]])
def test_a_bad_engine_variable_is_refused_before_any_work(tmp_path, monkeypatch, capsys, command):
    from minisim.cli import main

    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv(engine.ENGINE_VARIABLE, "fast")
    argv = [command[0], str(LOCKDOWN), *command[1:], "--duration", "1h"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "MINISIM_ENGINE='fast': expected one of auto, kernel, simpy" in err
    assert "Traceback" not in err and list(tmp_path.iterdir()) == []  # nothing written


@st.composite
def crowded_instants(draw):
    """Worlds where events meet at one instant: fixed behaviour lengths in whole seconds, people
    arriving and leaving on the second without jitter, failures and the music's end on the
    second; so a behaviour often ends as someone arrives, the music stops or a tick falls, and
    only the order of events at an instant tells the two paths apart."""
    from minisim.model.config import Person, Scripted, Visit
    from minisim.model.distributions import Fixed

    scenario = load_scenario(LOCKDOWN)
    seconds = st.integers(1, 40)
    behaviours = tuple(
        attrs.evolve(b, duration=Fixed(value_ms=draw(seconds) * 1000))
        for b in scenario.model.behaviours
    )
    model = attrs.evolve(
        scenario.model,
        behaviours=behaviours,
        failure_ms=draw(st.sampled_from([1000, 2000, 5000])),
        music_on_ms=draw(st.sampled_from([10_000, 20_000, 120_000])),
        music_restart=draw(st.booleans()),
        track_hold_ms=draw(st.sampled_from([0, 1000, 3000])),
        need_rule=draw(st.sampled_from(["present_and_perceived", "perceived"])),
    )
    people = []
    for i in range(draw(st.integers(1, 3))):
        visits = []
        t = draw(st.integers(0, 120)) * 60_000  # minutes after the start's midnight-relative hour
        for _ in range(draw(st.integers(1, 6))):
            length = draw(st.integers(1, 90)) * 1000 * draw(st.sampled_from([1, 60]))
            visits.append(Visit(start_ms=8 * HOUR + t, end_ms=8 * HOUR + t + length))
            t += length + draw(st.integers(1, 120)) * 1000
        people.append(Person(name=f"p{i}", schedule=Scripted(visits=tuple(visits))))
    noise = SensorNoise(miss_rate=draw(st.sampled_from([0.0, 0.05])), miss_ms=2000)
    scenario = attrs.evolve(
        scenario,
        model=model,
        people=tuple(people),
        perception=attrs.evolve(scenario.perception, user=noise),
        duration_ms=4 * HOUR,
    )
    policy = tuple(draw(st.lists(st.integers(0, N_ACTIONS - 1), min_size=16, max_size=16)))
    return scenario, draw(st.integers(0, 1000)), policy


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(crowded_instants())
def test_events_at_one_instant_run_in_the_same_order(world):
    scenario, seed, policy = world
    reference, fast = both(scenario, seed, policy, 0)
    assert fast == reference
