"""The overview topics agree with the lossless ones: every period recomputed here, in plain
Python, from the full topics of a real trace (real SimPy run, the MCAP file read back)."""

from __future__ import annotations

from pathlib import Path

import pytest
from trace_helpers import LOCKDOWN, read_all, write_trace

from minisim.model.spaces import BEHAVIOURS
from minisim.scenario import load_scenario
from minisim.trace.core import start_ns

MINUTE, HOUR = 60_000, 3_600_000
DRIVE_FIELDS = ("tiredness", "boredom", "social", "knowledge", "wellbeing")


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """3 h 30 min: three whole hours and a partial one, with noisy perception (misses)."""
    path = tmp_path_factory.mktemp("overview") / "run.mcap"
    overrides = {"duration": "210m", "perception.user.miss_rate": 0.2}
    scenario = load_scenario(LOCKDOWN, overrides)
    result, _ = write_trace(path, scenario, seed=3)
    messages, *_ = read_all(path)
    t0 = start_ns(scenario)
    by_topic: dict[str, list[tuple[int, dict]]] = {}
    for topic, t, m, _ in messages:
        by_topic.setdefault(topic, []).append(((t - t0) // 10**6, m))
    return by_topic, result.sim_ms, scenario


def _edges(end_ms: int, period: int) -> list[int]:
    return [*range(0, end_ms, period), end_ms]


def _value(points: list[tuple[int, float]], t: int) -> float:
    """The piecewise-linear path through ``points`` at ``t``."""
    for (ta, va), (tb, vb) in zip(points, points[1:], strict=False):
        if ta <= t <= tb:
            return va if tb == ta else va + (vb - va) * (t - ta) / (tb - ta)
    return points[-1][1]


def _path_stats(points, a: int, b: int) -> tuple[float, float, float]:
    """Mean (exact integral of the linear path / length), min and max over [a, b]."""
    inner = [(t, v) for t, v in points if a < t < b]
    path = [(a, _value(points, a)), *inner, (b, _value(points, b))]
    area = sum(
        (tb - ta) * (va + vb) / 2 for (ta, va), (tb, vb) in zip(path, path[1:], strict=False)
    )
    values = [v for _, v in path]
    return area / (b - a), min(values), max(values)


def _step_time(changes: list[tuple[int, object]], initial, a: int, b: int) -> dict:
    """Time in [a, b) spent in each state of a step function given by its changes."""
    spent: dict = {}
    state, since = initial, 0
    for t, s in [*changes, (b, None)]:
        lo, hi = max(since, a), min(t, b)
        if hi > lo:
            spent[state] = spent.get(state, 0) + hi - lo
        if t >= b:
            break
        state, since = s, t
    return spent


def _periods(by_topic, topic: str) -> list[tuple[int, dict]]:
    return by_topic[topic]


@pytest.mark.slow
@pytest.mark.parametrize("period, topic", [(MINUTE, "/overview/minute"), (HOUR, "/overview/hour")])
def test_overview_agrees_with_the_lossless_topics(trace, period, topic):
    by_topic, end_ms, scenario = trace
    edges = _edges(end_ms, period)
    overview = _periods(by_topic, topic)
    assert [t for t, _ in overview] == edges[1:]  # stamped at each period's end
    drives = by_topic["/drives"]
    paths = {f: [(t, m[f]) for t, m in drives] for f in DRIVE_FIELDS}
    # Behaviours: each message's behaviour runs from there to the next one (idle before).
    behaviour_changes = [(t, m["behaviour_name"]) for t, m in by_topic["/behaviour"]]
    ended = [(t, m["ended"]) for t, m in by_topic["/behaviour"] if m["ended"]["outcome"]]
    presence = [(t, m["count"]) for t, m in by_topic["/household/presence"]]
    perceived = [(t, m["user"]) for t, m in by_topic["/perception"] if m["sensor"] == "user"]
    # The user sensor misses while someone is with the robot and it perceives nobody.
    changes = sorted({t for t, _ in presence} | {t for t, _ in perceived})
    miss = []
    for t in changes:
        count = next((c for tc, c in reversed(presence) if tc <= t), 0)
        seen = next((p for tp, p in reversed(perceived) if tp <= t), False)
        miss.append((t, count > 0 and not seen))
    names = [p.name for p in scenario.people]
    checked = 0
    for (a, b), (_, m) in zip(zip(edges, edges[1:], strict=False), overview, strict=True):
        assert m["period_s"] == (b - a) / 1000
        for f in DRIVE_FIELDS:
            mean, low, high = _path_stats(paths[f], a, b)
            assert m[f]["mean"] == pytest.approx(mean, abs=1e-9), (a, f)
            assert m[f]["min"] == pytest.approx(low, abs=1e-9), (a, f)
            assert m[f]["max"] == pytest.approx(high, abs=1e-9), (a, f)
            assert low <= m[f]["mean"] <= high
        spent = _step_time(behaviour_changes, "idle", a, b)
        for name in (*BEHAVIOURS, "idle"):
            assert m["share"][name] == pytest.approx(spent.get(name, 0) / (b - a), abs=1e-12)
        assert sum(m["share"].values()) == pytest.approx(1.0)
        here = [e for t, e in ended if a <= t < b]
        assert m["behaviours"] == len(here)
        assert m["failures"] == sum(e["outcome"] == "failed" for e in here)
        assert m["losses"] == sum(e["outcome"] == "lost" for e in here)
        if here:
            assert m["reward"] == pytest.approx(sum(e["reward"] for e in here) / len(here))
        someone = _step_time(presence, 0, a, b)
        with_robot = sum(v for c, v in someone.items() if c > 0) / (b - a)
        assert m["with_robot"]["someone"] == pytest.approx(with_robot, abs=1e-12)
        mean_count = sum(c * v for c, v in someone.items()) / (b - a)
        assert m["with_robot"]["count"] == pytest.approx(mean_count, abs=1e-12)
        assert set(m["people"]) == set(names)
        missed = _step_time(miss, False, a, b).get(True, 0) / (b - a)
        assert m["perception"]["user_miss"] == pytest.approx(missed, abs=1e-12)
        checked += 1
    assert checked == len(edges) - 1
    # The run had something to show: behaviours of several kinds, misses, someone there.
    assert sum(m["perception"]["misses"] for _, m in overview) > 0
    assert max(m["with_robot"]["someone"] for _, m in overview) > 0
    assert len({n for _, n in behaviour_changes}) > 2


def test_learner_overview_agrees_with_the_steps(trace):
    by_topic, end_ms, scenario = trace
    acting = scenario.learning.acting
    steps = [(t, m) for t, m in by_topic["/learners/step"]]
    for topic, period in (("/learners/minute", MINUTE), ("/learners/hour", HOUR)):
        edges = _edges(end_ms, period)
        bounds = zip(edges, edges[1:], strict=False)
        periods = [(a, b, [s for t, s in steps if a <= t < b]) for a, b in bounds]
        # A period without updates has no message (no mean to show, no false 0 in a plot).
        updated = [(a, b, here) for a, b, here in periods if here]
        if period == MINUTE:
            assert len(updated) < len(periods)  # the run had minutes without a decision
        rows = by_topic[topic]
        assert [t for t, _ in rows] == [b for _, b, _ in updated]
        for (_, _, here), (_, m) in zip(updated, rows, strict=True):
            assert m["learner"] == acting and m["updates"] == len(here)
            temps = [s[acting]["temperature"] for s in here]
            assert m["temperature"] == pytest.approx(sum(temps) / len(temps))
            assert m["reward"] == pytest.approx(sum(s["reward"] for s in here) / len(here))
    # The temperature cools over the run (Boltzmann, docs/model.md §7).
    hours = by_topic["/learners/hour"]
    assert hours[-1][1]["temperature"] < hours[0][1]["temperature"]


def test_hours_are_their_minutes(trace):
    by_topic, end_ms, _ = trace
    minutes = by_topic["/overview/minute"]
    for t_h, hour in by_topic["/overview/hour"]:
        start = t_h - hour["period_s"] * 1000  # the last hour is partial
        mine = [m for t, m in minutes if start < t <= t_h]
        weights = [m["period_s"] for m in mine]
        assert hour["period_s"] == pytest.approx(sum(weights))
        mean = sum(w * m["wellbeing"]["mean"] for w, m in zip(weights, mine, strict=True)) / sum(
            weights
        )
        assert hour["wellbeing"]["mean"] == pytest.approx(mean, abs=1e-9)
        assert hour["wellbeing"]["min"] == min(m["wellbeing"]["min"] for m in mine)
        assert hour["failures"] == sum(m["failures"] for m in mine)


def test_twins_overview_per_robot(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "90m"})
    result, _ = write_trace(Path(tmp_path) / "twins.mcap", scenario, seed=1, mode="twins")
    messages, *_ = read_all(Path(tmp_path) / "twins.mcap")
    for lid in result.robots:
        minutes = [m for topic, _, m, _ in messages if topic == f"/{lid}/overview/minute"]
        learners = [m for topic, _, m, _ in messages if topic == f"/{lid}/learners/minute"]
        assert len(minutes) == 90
        assert len(learners) == sum(m["behaviours"] > 0 for m in minutes) > 60
        assert {m["learner"] for m in learners} == {lid}
