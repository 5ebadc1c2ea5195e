"""The robustness study's statistics (minisim/measure/compare.py): known answers, determinism,
bad input and a few properties."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from minisim.measure.compare import (
    Difference,
    Improvement,
    default_epsilon,
    iqm,
    paired_difference,
    policy_regret,
    probability_of_improvement,
    regret_area,
    time_to_epsilon,
)

finite = st.floats(-100, 100, allow_nan=False, allow_infinity=False)

# ---------------------------------------------------------------------------- regret curves


def test_policy_regret_is_oracle_minus_value():
    assert policy_regret(50.0, [40.0, 48.5, 51.0]) == [10.0, 1.5, -1.0]
    assert math.isnan(policy_regret(50.0, [math.nan])[0])


def test_regret_area_of_a_triangle():
    # regret 0 -> 10 -> 0 over 4 h: base 4, height 10
    assert regret_area([0.0, 2.0, 4.0], [0.0, 10.0, 0.0]) == pytest.approx(20.0)


def test_regret_area_uneven_spacing_and_one_point():
    # trapezoids: 1 h at mean 3, 3 h at mean 1.5
    assert regret_area([1.0, 2.0, 5.0], [4.0, 2.0, 1.0]) == pytest.approx(3.0 + 4.5)
    assert regret_area([3.0], [7.0]) == 0.0


@settings(max_examples=50)
@given(st.floats(-50, 50), st.lists(st.floats(0.01, 10), min_size=1, max_size=10))
def test_regret_area_of_a_constant_curve(c, gaps):
    t = np.concatenate([[0.0], np.cumsum(gaps)])
    assert regret_area(t, [c] * len(t)) == pytest.approx(c * t[-1], abs=1e-9)


@pytest.mark.parametrize(
    "t, r, message",
    [
        ([0.0, 1.0], [1.0], "same length"),
        ([], [], "at least one"),
        ([0.0, 1.0, 1.0], [1.0, 1.0, 1.0], "strictly increasing"),
        ([2.0, 1.0], [1.0, 1.0], "strictly increasing"),
        ([0.0, math.nan], [1.0, 1.0], "finite"),
    ],
)
def test_bad_curves_are_refused(t, r, message):
    with pytest.raises(ValueError, match=message):
        regret_area(t, r)
    with pytest.raises(ValueError, match=message):
        time_to_epsilon(t, r, 1.0)


def test_time_to_epsilon_on_hand_made_curves():
    t = [1.0, 2.0, 3.0, 4.0, 5.0]
    assert time_to_epsilon(t, [9, 5, 1, 0.5, 0.2], 1.0) == 3.0  # <= counts
    assert time_to_epsilon(t, [0, 0, 0, 0, 0], 1.0) == 1.0  # close from the start
    assert time_to_epsilon(t, [9, 5, 3, 2, 1.5], 1.0) is None  # never
    # dips below ε at 2 h, rises again at 3 h: it has not learnt until 4 h
    assert time_to_epsilon(t, [9, 0.5, 4, 0.5, 0.2], 1.0) == 4.0
    # close until the end, then wanders off: not settled
    assert time_to_epsilon(t, [0, 0, 0, 0, 2], 1.0) is None
    # an unjudged checkpoint does not count as close
    assert time_to_epsilon(t, [9, 0.5, math.nan, 0.5, 0.2], 1.0) == 4.0


@pytest.mark.parametrize("eps", [0.0, -1.0, math.nan])
def test_time_to_epsilon_needs_a_positive_epsilon(eps):
    with pytest.raises(ValueError, match="epsilon must be > 0"):
        time_to_epsilon([1.0, 2.0], [0.0, 0.0], eps)


@settings(max_examples=60)
@given(st.lists(st.floats(0, 10), min_size=1, max_size=12), st.floats(0.01, 10))
def test_time_to_epsilon_is_a_checkpoint_after_which_regret_stays_small(regret, eps):
    t = [0.5 * (i + 1) for i in range(len(regret))]
    got = time_to_epsilon(t, regret, eps)
    if got is None:
        assert regret[-1] > eps
    else:
        k = t.index(got)
        assert all(r <= eps for r in regret[k:])
        assert k == 0 or regret[k - 1] > eps  # the first such checkpoint


def test_default_epsilon_and_its_floor():
    assert default_epsilon(50.0, 30.0) == pytest.approx(0.4)
    assert default_epsilon(50.0, 30.0, fraction=0.1) == pytest.approx(2.0)
    # the oracle no better than random: still a positive, small ε
    assert 0 < default_epsilon(50.0, 60.0) == pytest.approx(0.02 * 0.05)
    assert 0 < default_epsilon(0.0, 0.0) == pytest.approx(0.02 * 1e-9)
    with pytest.raises(ValueError, match="fraction"):
        default_epsilon(50.0, 30.0, fraction=0.0)
    with pytest.raises(ValueError, match="finite"):
        default_epsilon(math.nan, 30.0)


# ------------------------------------------------------------------------ paired difference


def test_a_constant_shift_has_a_point_interval_and_no_warning():
    y = [10.0, 3.0, 7.5, -2.0, 40.0]
    x = [v + 0.25 for v in y]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = paired_difference(x, y, seed=1, n_resamples=99)
    assert got == Difference(0.25, (0.25, 0.25), 5)


def test_paired_ci_covers_the_truth_and_beats_the_unpaired_one():
    from scipy import stats

    rng = np.random.default_rng(7)
    household = rng.normal(50.0, 5.0, 200)  # the luck both learners share
    y = household + rng.normal(0.0, 0.5, 200)
    x = household + 0.5 + rng.normal(0.0, 0.5, 200)
    got = paired_difference(x, y, seed=3, n_resamples=999)
    assert got.n == 200
    assert got.ci[0] < 0.5 < got.ci[1]
    assert got.ci[0] <= got.mean <= got.ci[1]
    unpaired = stats.ttest_ind(x, y, equal_var=False).confidence_interval(0.95)  # Welch
    assert unpaired.low < 0.5 < unpaired.high
    assert (got.ci[1] - got.ci[0]) * 4 < unpaired.high - unpaired.low


def test_same_seed_same_interval_other_seed_other_interval():
    rng = np.random.default_rng(0)
    x, y = rng.normal(size=12), rng.normal(size=12)
    a = paired_difference(x, y, seed=5, n_resamples=199)
    assert paired_difference(x, y, seed=5, n_resamples=199) == a
    assert paired_difference(x, y, seed=6, n_resamples=199).ci != a.ci


def test_nan_pairs_are_dropped_pairwise():
    got = paired_difference([1.0, math.nan, 3.0, 5.0], [0.0, 2.0, math.nan, 4.0], seed=0)
    assert got.n == 2 and got.mean == 1.0 and got.ci == (1.0, 1.0)


def test_one_seed_has_no_interval_and_none_has_no_mean():
    one = paired_difference([3.0], [1.0], seed=0)
    assert one.mean == 2.0 and one.n == 1 and all(math.isnan(c) for c in one.ci)
    none = paired_difference([math.nan], [1.0], seed=0)
    assert none.n == 0 and math.isnan(none.mean)


def test_degenerate_bca_falls_back_to_percentile():
    # BCa cannot be computed here (its acceleration is 0/0); percentile can
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        got = paired_difference([0.0, 1e-300], [0.0, 0.0], seed=0, n_resamples=50)
    assert got.ci == (0.0, 1e-300)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"x": [1.0, 2.0], "y": [1.0]}, "same length"),
        ({"x": [[1.0]], "y": [[1.0]]}, "one-dimensional"),
        ({"x": [1.0, math.inf], "y": [1.0, 2.0]}, "infinities"),
        ({"x": [1.0, 2.0], "y": [0.0, 1.0], "confidence": 1.0}, "confidence"),
        ({"x": [1.0, 2.0], "y": [0.0, 1.0], "n_resamples": 1}, "n_resamples"),
    ],
)
def test_bad_pairs_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        paired_difference(seed=0, **kwargs)


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(finite, finite), min_size=2, max_size=10), st.integers(0, 2**32))
def test_the_interval_holds_the_mean(pairs, seed):
    x, y = zip(*pairs, strict=True)
    got = paired_difference(x, y, seed=seed, n_resamples=200)
    assert got.n == len(pairs)
    tol = 1e-9 * (1 + abs(got.mean))
    assert got.ci[0] - tol <= got.mean <= got.ci[1] + tol


# -------------------------------------------------------------------- probability, IQM


def test_fully_separated_samples():
    low, high = [1.0, 2.0, 3.0], [4.0, 5.0, 6.0, 7.0]
    got = probability_of_improvement(low, high, seed=0, n_resamples=200)
    assert got == Improvement(1.0, (1.0, 1.0), 3, 4)
    assert probability_of_improvement(low, high, lower_is_better=False, seed=0).mean == 0.0
    assert probability_of_improvement(high, low, lower_is_better=False, seed=0).mean == 1.0


def test_identical_samples_are_a_coin_toss():
    x = [3.0, 1.0, 4.0, 1.0, 5.0]
    got = probability_of_improvement(x, list(x), seed=0, n_resamples=500)
    assert got.mean == 0.5
    assert got.ci[0] < 0.5 < got.ci[1]


def test_ties_count_half_and_match_mann_whitney():
    from scipy import stats

    x, y = [1.0, 2.0, 2.0, 5.0], [2.0, 3.0, 0.0]
    # x higher than y: (1: 1 win) (2: 1 win, 1 tie) x2 (5: 3 wins) -> 6 + 1 = 7 of 12
    got = probability_of_improvement(x, y, lower_is_better=False, seed=0, n_resamples=100)
    u = stats.mannwhitneyu(x, y, alternative="greater").statistic
    assert got.mean == pytest.approx(7 / 12) == pytest.approx(u / 12)


def test_probability_is_deterministic_and_drops_nan_per_sample():
    x, y = [1.0, math.nan, 2.5, 0.5], [2.0, 3.0, 1.0]
    a = probability_of_improvement(x, y, seed=9, n_resamples=300)
    assert a == probability_of_improvement(x, y, seed=9, n_resamples=300)
    assert (a.n_x, a.n_y) == (3, 3)
    assert a.mean == pytest.approx(6.5 / 9)  # 1 ties with 1
    one = probability_of_improvement([1.0], y, seed=0)
    assert one.mean == pytest.approx(2.5 / 3) and all(math.isnan(c) for c in one.ci)


@settings(max_examples=30, deadline=None)
@given(st.lists(finite, min_size=1, max_size=8), st.lists(finite, min_size=1, max_size=8))
def test_x_better_than_y_plus_y_better_than_x_is_one(x, y):
    a = probability_of_improvement(x, y, seed=0, n_resamples=20)
    b = probability_of_improvement(y, x, seed=0, n_resamples=20)
    assert a.mean + b.mean == pytest.approx(1.0)
    assert 0.0 <= a.mean <= 1.0


def test_iqm_is_the_quarter_trimmed_mean():
    assert iqm([1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 100.0]) == pytest.approx(4.5)
    assert iqm([math.nan, 2.0, 4.0]) == 3.0
    assert math.isnan(iqm([])) and math.isnan(iqm([math.nan]))
