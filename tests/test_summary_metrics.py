"""The summary's learner figures on real runs (docs/model.md §9): ties, D-14's common states and
the wellbeing windows, recomputed from the run's own records."""

from __future__ import annotations

from pathlib import Path

import pytest

from minisim.measure.metrics import (
    agreeing_states,
    average_convergence,
    common_states,
    convergence_summary,
    state_convergence,
    tied_states,
)
from minisim.model.spaces import PAPER_POLICY, STATE_LABELS
from minisim.runner.summary import summarize
from minisim.scenario import load_scenario
from minisim.sim import simulation

SCENARIO = Path(__file__).resolve().parent.parent / "scenarios" / "lockdown-house.toml"


@pytest.fixture(scope="module")
def runs():
    scenario = load_scenario(SCENARIO, {"duration": "3h", "metrics.window": "1h"})
    out = {}
    for mode in ("shared", "twins"):
        result = simulation.run(scenario, 0, mode=mode, keep_steps=True)
        out[mode] = result, summarize(result)
    return out


def learner_results(result):
    return [
        (robot, lid, lr) for robot in result.robots.values() for lid, lr in robot.learners.items()
    ]


@pytest.mark.parametrize("mode", ["shared", "twins"])
def test_ties_count_as_wrong_and_are_listed(runs, mode):
    result, summary = runs[mode]
    some_tie = False
    for _, lid, lr in learner_results(result):
        entry = summary["learners"][lid]
        tied = tied_states(lr.q)
        some_tie |= bool(tied)
        assert entry["tied_states"] == [STATE_LABELS[s] for s in tied]
        agree = agreeing_states(lr.policy, PAPER_POLICY, tied)
        assert entry["policy_agreement"] == sum(agree)
        assert entry["wrong_states"] == [STATE_LABELS[s] for s, ok in enumerate(agree) if not ok]
        assert set(entry["tied_states"]) <= set(entry["wrong_states"])
        assert len(entry["wrong_states"]) == 16 - entry["policy_agreement"]
        # The greedy policy still acts in a tie: the lowest index, as the learner does.
        for s in tied:
            row = lr.q[s].tolist()
            assert lr.policy[s] == row.index(max(row))
    assert some_tie  # a 3-hour run leaves states never visited: the check is not vacuous


def test_shared_mode_convergence_is_each_learners_own(runs):
    # One trajectory for all learners: the common states are every learner's own.
    result, summary = runs["shared"]
    t = result.robots["robot"].trajectory
    for lid, entry in summary["learners"].items():
        own = convergence_summary(t.state, t.action, t.q_after[lid], PAPER_POLICY)
        assert {k: entry[k] for k in own} == own
        assert "convergence_own" not in entry
        assert len(summary["convergence_states_common"]) == entry["convergence_states"]


def test_twins_mode_compares_learners_on_the_states_all_visited(runs):
    result, summary = runs["twins"]
    figures = {
        lid: state_convergence(
            robot.trajectory.state,
            robot.trajectory.action,
            robot.trajectory.q_after[lid],
            PAPER_POLICY,
        )
        for robot, lid, _ in learner_results(result)
    }
    common = common_states(list(figures.values()))
    assert summary["convergence_states_common"] == [STATE_LABELS[s] for s in common]
    own_sets = [{s for s, f in enumerate(f) if f is not None} for f in figures.values()]
    assert set(common) == set.intersection(*own_sets)
    assert any(len(s) > len(common) for s in own_sets)  # the sets do differ in this run
    for lid, entry in summary["learners"].items():
        assert entry["convergence_states"] == len(common)
        expected = average_convergence(figures[lid], common)
        assert {k: entry[k] for k in expected} == expected
        assert entry["convergence_own"] == average_convergence(figures[lid])


@pytest.mark.parametrize("mode", ["shared", "twins"])
def test_both_wellbeing_windows_hold_the_same_samples(runs, mode):
    result, summary = runs[mode]
    end, window = result.sim_ms, result.scenario.metrics.window_ms
    for robot in result.robots.values():
        t = robot.trajectory.sample_t_ms
        every = result.scenario.metrics.sample_ms
        assert t == list(range(0, end, every))  # the end instant is not sampled
        first = [x for x in t if x < window]
        last = [x for x in t if end - window <= x < end]
        assert len(first) == len(last) == window // every
        mean_last = sum(
            w for x, w in zip(t, robot.trajectory.sample_wellbeing, strict=True) if x in last
        ) / len(last)
        entry = summary if mode == "shared" else summary["learners"][robot.name]
        assert entry["wellbeing"]["last_1h_mean"] == mean_last  # the same sum, in order
