"""The series a reproduce worker sends back: what the figures draw must be what the run did."""

from __future__ import annotations

import pytest
from conftest import LOCKDOWN

from minisim.measure.metrics import (
    binned_counts,
    binned_means,
    executions_series,
    visit_temperatures,
)
from minisim.model.spaces import N_ACTIONS, PAPER_POLICY
from minisim.runner import figure_series as fs
from minisim.runner.summary import summarize
from minisim.scenario import load_scenario
from minisim.sim.simulation import Simulation


def _without_wall(summary):
    return {k: v for k, v in summary.items() if k != "wall_seconds"}


def _run(mode: str, tail: bool):
    scenario = load_scenario(LOCKDOWN, {"duration": "8h", "learning.mode": mode})
    sim = Simulation(scenario, 3, keep_steps=True)
    tails = fs.collect(sim) if tail else {}
    return sim, tails, sim.run()


@pytest.mark.slow
def test_the_fine_tail_sampler_only_reads_the_run():
    for mode in ("shared", "twins"):
        plain = summarize(_run(mode, tail=False)[2])
        sampled = summarize(_run(mode, tail=True)[2])
        assert _without_wall(sampled) == _without_wall(plain)


def test_series_are_the_runs_own_numbers():
    sim, tails, result = _run("shared", tail=True)
    series = fs.extract(result, tails)
    robot = series["robots"]["robot"]
    tr = result.robots["robot"].trajectory
    for lid in ("q_learning", "q_lambda", "dyna_q_plus"):
        for s, a in enumerate(PAPER_POLICY):
            full = executions_series(tr.state, tr.action, tr.q_after[lid], s, a)
            assert robot["q_star"][lid][s] == full[: fs.Q_STAR_EXECUTIONS]
    # The last 5 minutes, one sample a second, ending a second before the end.
    end_s = result.sim_ms / 1000
    tail = robot["wellbeing_tail"]["t_s"]
    assert len(tail) == fs.TAIL_MS // fs.TAIL_SAMPLE_MS
    assert tail[0] == end_s - 300 and tail[-1] == end_s - 1
    assert all(0 <= w <= 100 for w in robot["wellbeing_tail"]["w"])
    # Regular samples where they overlap the fine ones agree (same drives, same instant).
    regular = dict(zip(tr.sample_t_ms, tr.sample_wellbeing, strict=True))
    shared = [(t, w) for t, w in zip(tail, robot["wellbeing_tail"]["w"], strict=True)]
    overlap = [(w, regular[int(t * 1000)]) for t, w in shared if int(t * 1000) in regular]
    assert overlap and all(a == b for a, b in overlap)
    head = robot["wellbeing_head"]["t_s"]
    assert head[0] == 0 and head[-1] < fs.HEAD_MS / 1000
    # Hourly bins: 8 of them; every step counted once; the first step chosen at T = t0.
    assert len(robot["actions"]) == 8 and all(len(b) == N_ACTIONS for b in robot["actions"])
    assert sum(map(sum, robot["actions"])) == len(tr)
    # Collected as the run went, they are what the per-step columns give, to the last bit.
    end = result.sim_ms
    assert robot["actions"] == binned_counts(tr.t_ms, tr.action, N_ACTIONS, fs.BIN_MS, end)
    for lid, lr in result.robots["robot"].learners.items():
        temperatures = visit_temperatures(tr.state, lr.exploration.temperature)
        expected = binned_means(tr.t_ms, temperatures, fs.BIN_MS, end)
        assert robot["temperature"][lid] == expected
    head = [i for i, t in enumerate(tr.sample_t_ms) if t < fs.HEAD_MS]
    assert robot["wellbeing_head"]["t_s"] == [tr.sample_t_ms[i] / 1000 for i in head]
    assert robot["wellbeing_head"]["w"] == [tr.sample_wellbeing[i] for i in head]
    t0 = sim.scenario.learning.learners[0][1].exploration.t0
    assert robot["temperature"]["dyna_q_plus"][0] < t0
    assert max(t for t in robot["temperature"]["dyna_q_plus"] if t is not None) <= t0
