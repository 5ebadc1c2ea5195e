"""D-14's convergence metrics and the wellbeing windows on hand-built series."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from minisim.measure.metrics import (
    agreeing_states,
    average_convergence,
    binned_counts,
    binned_means,
    common_states,
    converged_value,
    convergence_step,
    convergence_summary,
    executions_series,
    policy_agreement,
    stability_mse,
    state_convergence,
    tied_states,
    visit_temperatures,
    window_means,
)


def test_a_step_series_converges_where_it_settles():
    # 0 for 10 executions, then 1.0 for 90: q∞ = 1, tolerance 0.05, settled from the 11th.
    series = [0.0] * 10 + [1.0] * 90
    assert converged_value(series) == 1.0
    assert convergence_step(series) == 11


def test_a_series_inside_the_tolerance_from_the_start_converges_at_step_one():
    assert convergence_step([2.0, 2.05, 1.96, 2.0]) == 1


def test_the_tolerance_is_relative_with_an_absolute_floor():
    # q∞ = 10: 5 % is 0.5, so 10.4 is inside and 10.6 outside.
    assert convergence_step([10.6, 10.4] + [10.0] * 18) == 2
    # q∞ = 0.1: the 0.05 floor applies, 0.14 inside, 0.16 outside.
    assert convergence_step([0.16, 0.14] + [0.1] * 18) == 2


def test_noise_raises_the_mse():
    clean = [0.0] * 5 + [1.0] * 95
    noisy = [0.0] * 5 + [1.0 + (0.2 if i % 2 else -0.2) for i in range(95)]
    assert stability_mse(noisy) > stability_mse(clean)
    # Hand value for the clean step: q∞ = 1, five squared errors of 1 over 100 values.
    assert stability_mse(clean) == pytest.approx(0.05)


def test_an_unsettled_end_counts_the_full_length_and_empty_is_none():
    # q∞ is the mean of the last two values (5): the last value, 10, is outside 5 ± 0.25, so
    # the series never settled and counts all 20 executions
    assert convergence_step([0.0] * 19 + [10.0]) == 20
    # a last tenth of one value is q∞ itself: it settled at the last value
    assert convergence_step([1.0] * 9 + [5.0]) == 10
    assert convergence_step([]) is None and stability_mse([]) is None


@given(st.floats(-1e3, 1e3), st.integers(1, 200))
def test_a_constant_series_is_converged_and_stable(value, n):
    series = [value] * n
    assert convergence_step(series) == 1
    # q∞ is a mean: exact up to one rounding of the value.
    assert stability_mse(series) <= (1e-15 * abs(value)) ** 2


def test_the_series_takes_only_the_executions_of_the_pair():
    states = [0, 1, 0, 0, 2]
    actions = [3, 3, 3, 1, 3]
    q_after = [0.1, 0.2, 0.3, 0.4, 0.5]
    assert executions_series(states, actions, q_after, 0, 3) == [0.1, 0.3]


def test_convergence_summary_averages_over_the_states_with_data():
    # Two states, reference actions 0 and 1; state 1's pair is never executed.
    states = [0] * 20
    actions = [0] * 20
    q_after = [0.0] * 4 + [1.0] * 16
    out = convergence_summary(states, actions, q_after, [0, 1])
    assert out["convergence_states"] == 1
    assert out["convergence_steps_mean"] == 5
    assert out["mse_mean"] == pytest.approx(4 / 20)


@given(
    st.lists(
        st.tuples(st.integers(0, 3), st.integers(0, 2), st.floats(-5, 5)), min_size=1, max_size=60
    ),
    st.lists(st.integers(0, 2), min_size=4, max_size=4),
)
def test_convergence_summary_is_d14_on_each_states_series(steps, policy):
    states, actions, q_after = (list(c) for c in zip(*steps, strict=True))
    series = [executions_series(states, actions, q_after, s, a) for s, a in enumerate(policy)]
    series = [x for x in series if x]
    out = convergence_summary(states, actions, q_after, policy)
    assert out["convergence_states"] == len(series)
    if series:
        assert out["convergence_steps_mean"] == pytest.approx(
            sum(map(convergence_step, series)) / len(series)
        )
        assert out["mse_mean"] == pytest.approx(sum(map(stability_mse, series)) / len(series))
    else:
        assert out["convergence_steps_mean"] is None and out["mse_mean"] is None


def test_policy_agreement_without_ties():
    assert policy_agreement([0, 1, 2, 3], [0, 1, 0, 3]) == 3


def test_tied_states_are_the_rows_whose_max_is_shared():
    q = [
        [0.0, 0.0, 0.0],  # never updated: every action ties
        [1.0, 2.0, 0.5],  # unique max
        [-1.0, 0.0, 0.0],  # the first action tried and punished: the other two tie
        [3.0, -1.0, 3.0],  # a tie that is not at the lowest index
    ]
    assert tied_states(q) == [0, 2, 3]
    assert tied_states(np.array(q)) == [0, 2, 3]


def test_a_tie_agrees_with_nothing_even_when_the_lowest_index_is_the_reference():
    # The greedy policy breaks ties by the lowest index (sleep, 0): state 0 never updated, the
    # reference is 0 there too. Only a unique argmax equal to the reference agrees.
    q = [[0.0, 0.0], [0.0, 1.0], [2.0, 2.0]]
    policy = [0, 1, 0]
    reference = [0, 1, 0]
    tied = tied_states(q)
    assert tied == [0, 2]
    assert agreeing_states(policy, reference, tied) == [False, True, False]
    assert policy_agreement(policy, reference, tied) == 1
    assert policy_agreement(policy, reference) == 3  # a hand-written rule has no ties


def test_window_means_are_half_open_on_the_same_side():
    # The sampler samples at 0, 60, 120, 180 of a run covering [0, 240): the end is not taken.
    t = [0, 60, 120, 180]
    v = [10.0, 20.0, 30.0, 40.0]
    assert window_means(t, v, end_ms=240, window_ms=120) == (15.0, 35.0)
    # A sample at the end instant itself belongs to no window (the run does not reach it).
    assert window_means(t + [240], v + [99.0], end_ms=240, window_ms=120) == (15.0, 35.0)
    assert window_means([], [], 240, 120) == (None, None)
    # A window longer than the run covers all of it, both ways.
    assert window_means(t, v, end_ms=240, window_ms=1000) == (25.0, 25.0)


@given(st.integers(1, 50), st.integers(1, 20), st.integers(0, 500))
def test_both_windows_hold_the_same_number_of_samples(every, k, extra):
    # Samples every `every` from 0 while t < end (as Robot.sampler in a run of [0, end)), a
    # window of k periods: any half-open interval of k periods holds exactly k sampling instants.
    end = k * every + extra
    t = list(range(0, end, every))
    ones = [1.0] * len(t)
    first, last = window_means(t, [float(x) for x in t], end, k * every)
    assert first == sum(t[:k]) / k
    assert last == pytest.approx(sum(t[-k:]) / k)
    assert window_means(t, ones, end, k * every) == (1.0, 1.0)


def test_common_states_and_the_means_over_them():
    # Two learners: the first has series in states 0 and 1, the second in 1 and 2.
    a = state_convergence([0, 0, 1], [0, 0, 1], [0.0, 1.0, 2.0], [0, 1, 0])
    b = state_convergence([1, 2, 2], [1, 0, 0], [5.0, 1.0, 1.0], [0, 1, 0])
    assert a[2] is None and b[0] is None
    assert common_states([a, b]) == [1]
    assert common_states([]) == []
    assert average_convergence(b, [1]) == {
        "convergence_steps_mean": 1,
        "mse_mean": 0.0,
        "convergence_states": 1,
    }
    assert average_convergence(a, []) == {
        "convergence_steps_mean": None,
        "mse_mean": None,
        "convergence_states": 0,
    }
    with pytest.raises(ValueError):
        average_convergence(a, [2])  # a state without a series for this learner
    # Without ``among``: every state with a series, i.e. convergence_summary.
    assert average_convergence(a) == convergence_summary(
        [0, 0, 1], [0, 0, 1], [0.0, 1.0, 2.0], [0, 1, 0]
    )


def test_visit_temperatures_use_the_count_before_each_step():
    seen = []
    temps = visit_temperatures([3, 3, 5, 3], lambda n: seen.append(n) or 100.0 / (1 + n))
    assert seen == [0, 1, 0, 2]
    assert temps == [100.0, 50.0, 100.0, 100.0 / 3]


def test_binned_means_and_counts_by_hand():
    t = [0, 999, 1000, 2500, 3000]
    assert binned_means(t, [1.0, 3.0, None, 4.0, 6.0], 1000, 3000) == [2.0, None, 5.0]
    assert binned_counts(t, [0, 1, 1, 2, 2], 3, 1000, 3000) == [[1, 1, 0], [0, 1, 0], [0, 0, 2]]


def test_the_t_quantile_table_is_scipys_bit_for_bit_and_mean_ci_needs_no_scipy_stats():
    import subprocess
    import sys

    from scipy import stats

    from minisim.measure.t_quantiles import T975, t975

    assert len(T975) == 100
    for df in (*range(1, 101), 101, 250, 10_000, 2.5, 37.3):
        assert t975(df) == float(stats.t.ppf(0.975, df)), df
    with pytest.raises(ValueError, match="at least 1"):
        t975(0)
    code = (
        "import sys; from minisim.measure.metrics import mean_ci; "
        "print(mean_ci([1.0, 2.0, 4.0]), 'scipy.stats' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().endswith("False"), out.stdout
