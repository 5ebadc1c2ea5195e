"""The study's analysis on constructed cases: regret, time to ε and paired differences worked
out by hand, the oracle's raced options (D-23), and the report's trend notes."""

from __future__ import annotations

import pytest

from minisim.studies.robustness import analysis, report
from minisim.studies.robustness.values import Values, valuing_scenario

#: A test's oracles stay in its own folder (the user cache is tested on its own).
pytestmark = pytest.mark.usefixtures("no_user_cache")


# ---------------------------------------------------------------- the analysis


def _rows_and_values(world: str, seeds: list[int]):
    """Two learners over checkpoints 0, 1, 2 h, with policy values made up by hand: ``a``
    reaches the oracle at 1 h and stays, ``b`` gets within 0.1 of it at 2 h; both visit states
    0 and 1 only and end with the same actions there."""
    oracle, random_, p_start = "7" * 16, "random", "0" * 16
    p_a, p_b = oracle, "77" + "0" * 14  # b differs from a in states 2..15 only
    value = {oracle: 80.0, random_: 40.0, p_start: 50.0, p_b: 79.9}
    rows = []
    for i, _seed in enumerate(seeds):
        visited = [0.6, 0.4] + [0.0] * 14
        rows.append(
            {
                "seed": 1000 + i,
                "seed_index": i,
                "learners": {
                    "a": {
                        "policies": [p_start, p_a, p_a],
                        "lived": [None, 55.0, 75.0],
                        "visited": visited,
                    },
                    "b": {
                        "policies": [p_start, p_start, p_b],
                        "lived": [None, 50.0, 70.0],
                        "visited": visited,
                    },
                },
            }
        )
    values = Values(
        [
            {
                "status": "ok",
                "world": world,
                "seed": s,
                "policies": list(value),
                "values": [{"wellbeing": v} for v in value.values()],
            }
            for s in seeds
        ]
    )
    return rows, values, {"oracle": tuple([7] * 16), "random": "random"}


def test_regret_time_to_epsilon_and_paired_differences_on_a_constructed_cell():
    seeds = [11, 12, 13]
    rows, values, baselines = _rows_and_values("w", seeds)
    summary, curves = analysis.analyse_cell(
        learners=["a", "b"],
        reference="a",
        checkpoints_h=[0.0, 1.0, 2.0],
        epsilon_fraction=0.02,
        rows=rows,
        values=values,
        world="w",
        evaluation=seeds,
        baselines=baselines,
    )
    assert summary["epsilon"] == pytest.approx(0.8)  # 2 % of 80 − 40
    a, b = summary["learners"]["a"], summary["learners"]["b"]
    assert a["final_regret"] == pytest.approx(0.0) and b["final_regret"] == pytest.approx(0.1)
    # a: regret 30, 0, 0 -> area 15 point·h, within ε from 1 h; b: 30, 30, 0.1 -> 45, 2 h
    assert a["area"] == pytest.approx(15.0) and b["area"] == pytest.approx(45.05)
    assert a["time_to_eps_h"] == 1.0 and b["time_to_eps_h"] == 2.0
    d = b["paired_vs_reference"]
    assert d["final_regret"]["mean"] == pytest.approx(0.1)
    assert d["area"]["mean"] == pytest.approx(30.05)
    assert d["time_to_eps_h"]["mean"] == pytest.approx(1.0)
    assert d["time_to_eps_h"]["censored"] == 0
    assert d["probability_of_improvement"]["mean"] == pytest.approx(0.0)  # b never better
    # the final policies differ only in states nobody visits: indistinguishable
    assert a["indistinguishable_from"] == ["b"] and b["indistinguishable_from"] == ["a"]
    # ... yet their values differ (79.9 against 80): not the same runs on the evaluation
    assert a["same_runs_as"] == [] and b["same_runs_as"] == []
    lived = [c for c in curves if c["learner"] == "b" and c["checkpoint_h"] == 2.0]
    assert [c["lived_regret"] for c in lived] == pytest.approx([10.0] * 3)
    assert summary["above_oracle"] == []
    notes = report.separation_notes([{"world": "w", "settings": {}, **summary}], ["a", "b"], "w")
    assert len(notes) == 1 and "a and b" in notes[0]


def test_the_best_constant_and_learner_finals_are_raced_as_the_oracles_options(house):
    """raced_best (D-23): with a margin nobody falls below it is the exact argmax of the
    means over the search households; with the study's margin a candidate stops only where
    it is that far behind the best so far, and the winner is the best of those that went on."""
    import attrs

    from minisim.model.config import Metrics
    from minisim.model.spaces import N_ACTIONS, N_STATES
    from minisim.runner.keys import scenario_digest
    from minisim.runner.policy_value import run_here
    from minisim.studies.robustness.values import raced_best, value_all

    scenario = attrs.evolve(house, duration_ms=40 * 60_000)
    scenario = valuing_scenario(
        attrs.evolve(scenario, metrics=Metrics(sample_ms=10_000, warmup_ms=300_000))
    )
    world, seeds = scenario_digest(scenario), [11, 12, 13, 14]
    constants = [(a,) * N_STATES for a in range(N_ACTIONS)]
    exact = Values()
    value_all(exact, scenario, constants, seeds, run_here)
    best = max(constants, key=lambda p: exact.mean(world, seeds, p))
    assert raced_best(Values(), scenario, constants, seeds, run_here, race=1e9) == best
    raced = Values()
    winner = raced_best(raced, scenario, constants, seeds, run_here, race=2.0)
    went_on = [p for p in constants if all(raced.has(world, s, p) for s in seeds)]
    assert winner == max(went_on, key=lambda p: raced.mean(world, seeds, p))
    stopped = [p for p in constants if p not in went_on]
    assert stopped  # the behaviours that fail where nobody is do not go on
    for p in stopped:
        k = sum(raced.has(world, s, p) for s in seeds)
        top = max(
            raced.mean(world, seeds[:k], q) for q in constants if raced.has(world, seeds[k - 1], q)
        )
        assert (
            raced.mean(world, seeds[:k], p) < top - min(2.0, max(2.0 / 2 ** (k - 1), 0.5)) + 1e-12
        )


def test_trend_notes_say_how_regret_and_value_move_and_why_regret_can_fall():
    from minisim.studies.robustness.report import trend_notes

    def cell(miss, oracle, regret):
        return {
            "world": "w",
            "settings": {"perception.user.miss_rate": miss},
            "oracle": {"value": oracle},
            "learners": {"a": {"final_regret": regret}},
        }

    falling = [cell(0, 40.0, 10.0), cell(0.1, 37.0, 9.0), cell(0.3, 34.0, 7.0)]
    notes = trend_notes(falling, "w", ["a"])
    assert "40.0 → 34.0" in notes[0] and "a 10.0 → 7.0 (30.0 → 27.0)" in notes[0]
    assert len(notes) == 2 and "each cell's own oracle" in notes[1]
    assert notes[1].endswith("the oracle's value fell, a's value fell less.")
    # a learner whose value rose as the oracle's fell (a new user's Q(lambda)): said so
    gaining = [cell(0, 39.0, 7.1), cell(0.3, 34.0, 1.7)]  # value 31.9 -> 32.3
    assert trend_notes(gaining, "w", ["a"])[1].endswith("fell, a's value rose.")
    rising = [cell(0, 85.0, 0.5), cell(0.3, 85.0, 4.7)]
    assert len(trend_notes(rising, "w", ["a"])) == 1  # no fall to explain
    assert trend_notes(rising[:1], "w", ["a"]) == []  # one setting: no trend
