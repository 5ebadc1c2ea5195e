"""The streaming tally (issue 14, item 8): the same numbers as the per-step columns, in memory
that does not grow with the run."""

from __future__ import annotations

import math
import random
import tracemalloc

import pytest
from conftest import LOCKDOWN

from minisim import runner
from minisim.learners.dyna_q_plus import BONUS_TABLE
from minisim.measure import value
from minisim.measure.accumulators import RunningSum, SpilledSeries
from minisim.measure.metrics import (
    converged_value,
    convergence_step,
    reference_series,
    stability_mse,
    window_means,
)
from minisim.measure.tally import trajectory_series
from minisim.model.config import HOUR
from minisim.model.spaces import PAPER_POLICY
from minisim.scenario import load_scenario
from minisim.sim import simulation


def _awkward_floats(rng: random.Random, n: int) -> list[float]:
    """Values whose sum depends on the order and method of addition."""
    out = []
    for _ in range(n):
        out.append(rng.choice([1e16, -1e16, 1.0, 0.1, -0.3, 1e-9, 3.0e8]) * rng.random())
    return out


@pytest.mark.parametrize("seed", range(5))
def test_a_running_sum_is_the_builtin_sum_to_the_last_bit(seed):
    xs = _awkward_floats(random.Random(seed), 2000)
    total = RunningSum()
    for i, x in enumerate(xs):
        total.add(x)
        if i % 97 == 0:
            assert total.value == sum(xs[: i + 1])
    assert total.value == sum(xs) and total.n == len(xs)
    assert total.mean() == sum(xs) / len(xs)
    assert RunningSum().mean() is None


def test_a_running_sum_keeps_inf_and_nan_as_sum_does():
    for xs in ([1.0, math.inf, 2.0], [math.inf, -math.inf], [1e308, 1e308, -1e308]):
        total = RunningSum()
        for x in xs:
            total.add(x)
        assert repr(total.value) == repr(sum(xs))


@pytest.mark.parametrize(("n", "spill", "read"), [(0, 3, 2), (1, 1, 1), (50, 7, 5), (333, 16, 64)])
def test_a_spilled_series_reads_as_the_list_it_was_fed(n, spill, read):
    xs = _awkward_floats(random.Random(n), n)
    series = SpilledSeries(spill=spill, read=read)
    for x in xs:
        series.append(x)
    assert len(series) == n
    assert list(series) == xs
    assert list(reversed(series)) == xs[::-1]
    for i in (0, n // 2, n - 1, -1, -n):
        if -n <= i < n:
            assert series[i] == xs[i]
    with pytest.raises(IndexError):
        series[n]
    for a, b in ((0, n), (n // 3, n - 1), (-max(1, n // 10), None), (5, 2)):
        assert list(series[a:b]) == xs[a:b]
        assert len(series[a:b]) == len(xs[a:b])
    if n:  # D-14's metrics read the series only as a sequence: the same numbers either way
        assert converged_value(series) == converged_value(xs)
        assert convergence_step(series) == convergence_step(xs)
        assert stability_mse(series) == stability_mse(xs)
    series.close()
    assert len(series) == 0


def test_a_settling_series_gives_the_same_d14_figures_spilled_or_not():
    rng = random.Random(3)
    xs = [10 * math.exp(-i / 200) + rng.gauss(0, 0.01) for i in range(5000)]
    series = SpilledSeries(spill=64, read=100)
    for x in xs:
        series.append(x)
    step = convergence_step(xs)
    assert 1 < step < len(xs)  # the scan stops inside the file, not at either end
    assert convergence_step(series) == step
    assert stability_mse(series) == stability_mse(xs)


def _with_steps(overrides, seed=2, mode="shared", **kw):
    scenario = load_scenario(LOCKDOWN, overrides)
    return simulation.run(scenario, seed, mode=mode, keep_steps=True, **kw)


@pytest.mark.parametrize("mode", ["shared", "twins"])
@pytest.mark.parametrize("stop_after", [None, 4])
def test_the_tally_gives_the_columns_numbers(mode, stop_after):
    overrides = {"duration": "9h", "metrics.sample_every": "7m", "metrics.window": "2h"}
    calls = []

    def stop():
        calls.append(1)
        return stop_after is not None and len(calls) > stop_after

    result = _with_steps(overrides, mode=mode, should_stop=stop)
    assert result.interrupted == (stop_after is not None)
    end, metrics = result.sim_ms, result.scenario.metrics
    for robot in result.robots.values():
        tally, steps = robot.tally, robot.trajectory
        assert tally.actions == len(steps)
        assert tally.window_means(end) == window_means(
            steps.sample_t_ms, steps.sample_wellbeing, end, metrics.window_ms
        )
        expected = value.figures(
            steps.sample_t_ms,
            steps.sample_wellbeing,
            steps.t_ms,
            steps.reward,
            steps.outcome,
            metrics.warmup_ms,
            end,
        )
        assert tally.value(metrics.warmup_ms, end) == expected
        for lid in robot.learners:
            by_state = reference_series(steps.state, steps.action, steps.q_after[lid], PAPER_POLICY)
            assert [list(s) for s in tally.d14[lid]] == by_state
        # The summary's per-hour series, streamed, are those of the columns (minisim plot).
        schedules = {
            lid: getattr(lr.exploration, "temperature", None) for lid, lr in robot.learners.items()
        }
        assert tally.hourly.series(end) == trajectory_series(steps, schedules, end)


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(6))
def test_the_streamed_hourly_series_is_that_of_the_columns(seed):
    """Synthetic steps and samples at awkward places (steps over several hours, ending on an
    hour, hours without any, a sample or a step at the end), read at ends all along: what
    HourlySeries streams is what hourly.series gives of the columns fed so far."""
    from minisim.events import FAILED, LOST, SUCCESS
    from minisim.measure.hourly import BIN_MS, HourlySeries
    from minisim.measure.hourly import series as hourly_series

    rng = random.Random(seed)
    schedules = {"a": lambda n: 100.0 / (n + 1), "none": None, "b": lambda n: None if n % 3 else n}
    hourly = HourlySeries(schedules)
    cols = {k: [] for k in ("end", "dur", "action", "outcome", "state", "st", "sw")}
    sample_every = rng.choice([60_000, 7 * 60_000, 2 * BIN_MS])
    next_sample = 0
    t = 0
    checked = 0
    for _ in range(300):
        gap = rng.choice([0, 0, 1, 500, 30_000, BIN_MS, 3 * BIN_MS])
        dur = rng.choice([1, 2_000, 45_000, 2 * BIN_MS + 7, BIN_MS - (t + gap) % BIN_MS])
        end = t + gap + dur
        while next_sample <= end:
            w = rng.random() * 100
            hourly.sample(next_sample, w)
            cols["st"].append(next_sample)
            cols["sw"].append(w)
            last_sample, next_sample = next_sample, next_sample + sample_every
        s, a = rng.randrange(16), rng.randrange(8)
        outcome = rng.choice([SUCCESS, SUCCESS, FAILED, LOST])
        hourly.step(end, s, a, outcome, dur)
        step = {"end": end, "dur": dur, "action": a, "outcome": outcome, "state": s}
        for key, v in step.items():
            cols[key].append(v)
        t = end
        if rng.random() < 0.2:
            # A run ending here (with the sample at the end, if one is there) or a little later.
            at = rng.choice([t, t + 1, next_sample]) if last_sample <= t else last_sample
            temps = {
                lid: (cols["end"], [None if f is None else f(n) for n in _visits(cols["state"])])
                for lid, f in schedules.items()
            }
            expected = hourly_series(
                sample_t_ms=cols["st"],
                sample_wellbeing=cols["sw"],
                step_end_ms=cols["end"],
                step_duration_ms=cols["dur"],
                step_action=cols["action"],
                step_outcome=cols["outcome"],
                temperatures=temps,
                end_ms=max(at, 1),
            )
            assert hourly.series(max(at, 1)) == expected, at
            checked += 1
    assert checked > 20


def _visits(states):
    """Per step, how many earlier steps were in its state (t_A(s) of the temperature)."""
    seen = [0] * 16
    out = []
    for s in states:
        out.append(seen[s])
        seen[s] += 1
    return out


def test_the_value_at_another_warmup_is_refused_not_guessed():
    result = _with_steps({"duration": "2h"})
    tally = result.robots["robot"].tally
    with pytest.raises(ValueError, match="tally kept the value"):
        tally.value(tally.warmup_ms + 1, result.sim_ms)


def test_a_run_with_its_own_warmup_values_after_it():
    scenario = load_scenario(LOCKDOWN, {"duration": "3h"})
    spec = runner.RunSpec(scenario, 1, summarize=False, warmup_ms=2 * HOUR, keep_steps=True)
    with runner.Run(spec) as run:
        run.advance()
        steps = run.simulation.worlds["robot"].trajectory
        out = run.finish()
    expected = value.figures(
        steps.sample_t_ms, steps.sample_wellbeing, steps.t_ms, steps.reward, steps.outcome,
        2 * HOUR, 3 * HOUR,
    )  # fmt: skip
    assert out.values["robot"] == expected


def _peak_bytes(duration: str) -> int:
    """tracemalloc's peak over one whole untraced run: simulation, summary and value."""
    scenario = load_scenario(LOCKDOWN, {"duration": duration, "metrics.judge_households": 0})
    spec = runner.RunSpec(scenario, 0)
    tracemalloc.start()
    try:
        runner.execute(spec)
        return tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()


@pytest.mark.slow
def test_peak_memory_does_not_grow_with_the_runs_length():
    # The per-step lists this replaced grew ~0.9 MB per simulated day (1 -> 5 days: 1.7 -> 5.9
    # MB of peak). What is left to grow is bounded: the Dyna-Q+ bonus table (BONUS_TABLE
    # floats, full after ~5 days: ~0.4 MB) and D-14's in-memory buffers (a few KB per state).
    _peak_bytes("1h")  # imports and first-call caches, out of the comparison
    short, long = _peak_bytes("1d"), _peak_bytes("4d")
    assert long - short < 32 * BONUS_TABLE + 300_000, (short, long)
