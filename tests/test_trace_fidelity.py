"""A trace is faithful to its run: drives lossless against the tick integrator (docs/model.md
D-1), the same bytes for the same seed however the run is sliced, and every robot, learner,
person and extended scenario file of the run in it."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import household_scenario, with_model
from mcap.reader import make_reader
from trace_helpers import LOCKDOWN, ROOT, assert_each_lane_in_time_order, read_all, write_trace

from minisim.model.config import DAY, HOUR
from minisim.model.drives import FIXED
from minisim.runner.summary import summarize
from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.trace.core import start_ns
from minisim.trace.writer import TraceWriter


def _max_error(points, truth):
    """Largest |linear interpolation of sorted (time, value) points - truth| over (time, value)
    pairs sorted by time (one merge pass)."""
    worst, i = 0.0, 0
    for t, expected in truth:
        while i + 1 < len(points) and points[i + 1][0] <= t:
            i += 1
        (t0, v0) = points[i]
        if i + 1 < len(points) and points[i + 1][0] > t0:
            t1, v1 = points[i + 1]
            value = v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        else:
            value = v0
        worst = max(worst, abs(value - expected))
    return worst


@pytest.mark.slow
def test_drives_are_lossless_against_the_tick_integrator_over_a_day(tmp_path):
    # Interior ideals (social ideal 60) make deficits turn between bounds: those kinks too.
    scenario = with_model(household_scenario(duration_ms=DAY), integrator="tick")
    drives = list(scenario.model.drives)
    import attrs

    drives[2] = attrs.evolve(drives[2], ideal=60.0)
    scenario = with_model(scenario, drives=tuple(drives))
    path = tmp_path / "lossless.mcap"
    writer = TraceWriter(path, scenario, seed=2, mode="shared")
    sim = simulation.Simulation(scenario, 2, subscribers=[writer])
    world = sim.worlds["robot"]
    truth = []

    def probe():
        # NORMAL priority: runs after the tick process (URGENT) at each tick instant.
        env = world.env
        while True:
            truth.append((env.now, tuple(world.robot.clock.values)))
            yield env.timeout(scenario.model.tick_ms)

    world.env.process(probe())
    sim.run()
    writer.close()
    messages, *_ = read_all(path)
    t0 = start_ns(scenario)
    drive_pts = [((t - t0) // 10**6, m) for topic, t, m, _ in messages if topic == "/drives"]
    stim_pts = [((t - t0) // 10**6, m) for topic, t, m, _ in messages if topic == "/stimuli"]
    assert len(drive_pts) < len(truth) / 20  # a small fraction of the ticks
    errors = {}
    for i, name in enumerate(("tiredness", "boredom", "social", "knowledge")):
        ideal = scenario.model.drives[i].ideal
        errors[name] = _max_error(
            [(t, m[name]) for t, m in drive_pts], [(t, v[i] / FIXED) for t, v in truth]
        )
        errors[f"deficit_{name}"] = _max_error(
            [(t, m[f"deficit_{name}"]) for t, m in drive_pts],
            [(t, abs(v[i] / FIXED - ideal)) for t, v in truth],
        )
    for i, name in ((4, "user"), (5, "music")):
        errors[name] = _max_error(
            [(t, m[name]) for t, m in stim_pts], [(t, v[i] / FIXED) for t, v in truth]
        )
    assert max(errors.values()) < 1e-9, errors


@pytest.mark.slow
def test_same_seed_same_bytes_and_tracing_changes_nothing(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "6h"})
    a, _ = write_trace(tmp_path / "a.mcap", scenario, seed=7)
    b, _ = write_trace(tmp_path / "b.mcap", scenario, seed=7)
    c, _ = write_trace(tmp_path / "c.mcap", scenario, seed=8)
    # The same file named another way on the command line: the same bytes.
    elsewhere = load_scenario(
        ROOT / "scenarios" / ".." / "scenarios" / LOCKDOWN.name, {"duration": "6h"}
    )
    write_trace(tmp_path / "d.mcap", elsewhere, seed=7)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "d.mcap").read_bytes()
    assert (tmp_path / "a.mcap").read_bytes() != (tmp_path / "c.mcap").read_bytes()
    untraced = simulation.run(scenario, 7)
    strip = lambda s: {k: v for k, v in s.items() if k != "wall_seconds"}  # noqa: E731
    assert strip(summarize(untraced)) == strip(summarize(a))


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["shared", "twins"])
def test_the_bytes_do_not_depend_on_how_the_run_is_sliced(tmp_path, monkeypatch, mode):
    # The writer takes its records at slice ends (a list's append in between): however the
    # run is cut, every record reaches it, in order.
    scenario = load_scenario(LOCKDOWN, {"duration": "5h"})
    write_trace(tmp_path / "hourly.mcap", scenario, seed=2, mode=mode)
    monkeypatch.setattr(simulation, "SLICE_MS", 13 * 60_000 + 7)
    write_trace(tmp_path / "sliced.mcap", scenario, seed=2, mode=mode)
    hourly = (tmp_path / "hourly.mcap").read_bytes()
    assert len(hourly) > 100_000
    if mode == "shared":
        assert hourly == (tmp_path / "sliced.mcap").read_bytes()
    else:
        # Twins' records interleave slice by slice: messages of the two robots at one instant
        # may swap places in the file, each topic's are the same.
        def by_topic(path):
            topics = {}
            for topic, t, message, _ in read_all(path)[0]:
                topics.setdefault(topic, []).append((t, message))
            return topics

        assert by_topic(tmp_path / "hourly.mcap") == by_topic(tmp_path / "sliced.mcap")


@pytest.mark.slow
def test_twins_trace_prefixes_robot_topics_and_logs_people_once(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "4h"})
    path = tmp_path / "twins.mcap"
    result, _ = write_trace(path, scenario, seed=1, mode="twins")
    messages, *_ = read_all(path)
    topics = {t for t, *_ in messages}
    for lid in result.robots:
        assert {f"/{lid}/drives", f"/{lid}/behaviour", f"/{lid}/learners/step"} <= topics
        assert {f"/{lid}/overview/minute", f"/{lid}/learners/hour"} <= topics
    assert "/drives" not in topics
    presence = [(t, m) for topic, t, m, _ in messages if topic == "/household/presence"]
    # The twins share one household: its people are logged once, as in a shared-mode run.
    write_trace(tmp_path / "shared.mcap", scenario, seed=1)
    shared, *_ = read_all(tmp_path / "shared.mcap")
    assert presence and presence == [
        (t, m) for topic, t, m, _ in shared if topic == "/household/presence"
    ]
    assert_each_lane_in_time_order(messages)


def test_drives_hz_adds_regular_samples(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "1h", "trace.drives_hz": 1})
    _, writer = write_trace(tmp_path / "hz.mcap", scenario)
    messages, *_ = read_all(tmp_path / "hz.mcap")
    t0 = start_ns(scenario)
    seconds = {
        (t - t0) // 10**9
        for topic, t, *_ in messages
        if topic == "/drives" and (t - t0) % 10**9 == 0
    }
    assert set(range(0, 3600)) <= seconds
    assert HOUR  # one simulated hour at 1 Hz


def test_a_trace_carries_every_file_its_scenario_extends(tmp_path):
    """noisy-perception.toml extends lockdown-house.toml: the trace attaches both texts, so the
    trace alone is enough to run the scenario again."""
    root = Path(__file__).resolve().parent.parent / "scenarios"
    scenario = load_scenario(root / "noisy-perception.toml", {"duration": "30m"})
    path = tmp_path / "np.mcap"
    write_trace(path, scenario, seed=0)
    with path.open("rb") as f:
        attached = {a.name: a.data.decode() for a in make_reader(f).iter_attachments()}
    assert attached == {
        "noisy-perception.toml": (root / "noisy-perception.toml").read_text(),
        "lockdown-house.toml": (root / "lockdown-house.toml").read_text(),
    }


def test_names_that_are_no_python_identifiers_reach_the_trace(tmp_path):
    # A learner id is a TOML key ([learners.my-q]) and a person's name any string: the
    # messages keyed by them (/learners/step, the overview's people) must still be written.
    scenario_file = tmp_path / "odd.toml"
    scenario_file.write_text(
        f'extends = "{LOCKDOWN.as_posix()}"\n'
        'duration = "90m"\n'
        "[learners.my-q]\n"
        'kind = "q_learning"\n'
        "[learning]\n"
        'learners = ["my-q", "dyna_q_plus"]\n'
        'acting = "my-q"\n'
        "[[person]]\n"
        'name = "Ana María"\n'
        'visits = ["00:10-00:50"]\n',
        encoding="utf-8",
    )
    scenario = load_scenario(scenario_file)
    result, _ = write_trace(tmp_path / "odd.mcap", scenario, seed=2)
    messages, *_ = read_all(tmp_path / "odd.mcap")
    steps = [m for topic, _, m, _ in messages if topic == "/learners/step"]
    traj = result.robots["robot"].trajectory
    assert len(steps) == len(traj.action) > 0
    for lid in ("my-q", "dyna_q_plus"):
        assert [m[lid]["q_after"] for m in steps] == traj.q_after[lid]
    minutes = [m for topic, _, m, _ in messages if topic == "/overview/minute"]
    assert len(minutes) == 90
    assert set(minutes[0]["people"]) == {p.name for p in scenario.people}
    assert "Ana María" in minutes[0]["people"]
    learner = [m for topic, _, m, _ in messages if topic == "/learners/minute"]
    assert {m["learner"] for m in learner} == {"my-q"}
