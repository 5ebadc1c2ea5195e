"""Exploration (docs/model.md §7): Boltzmann's temperature schedule and softmax, ε-greedy. The
frequencies are checked by chi-square tests at p > 1e-3 with fixed seeds: a wrong distribution
fails them by many orders of magnitude at these sample sizes."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from learner_helpers import P_MIN, make
from scipy import stats

from minisim.learners import Boltzmann, EpsilonGreedy, QLearning, RandomBlocks

# -- exploration ----------------------------------------------------------------------------


def test_boltzmann_temperature_schedule():
    b = Boltzmann()  # t0 = 100, dr = −0.002, t_min = 0.1 (D-9)
    assert b.temperature(0) == 100.0
    assert b.temperature(1000) == pytest.approx(100 * math.exp(-2))  # 13.53, not 0.1 (D-9)
    assert b.temperature(1000) == pytest.approx(13.5335, abs=1e-4)
    assert b.temperature(10_000) == 0.1  # 100·e⁻²⁰ = 2e-7: the floor
    assert Boltzmann(t_min=20.0).temperature(1000) == 20.0
    assert Boltzmann(dr=-0.0069).temperature(1000) == pytest.approx(0.1008, abs=1e-4)


def test_learner_temperature_uses_real_actions_in_the_state():
    ql = make(QLearning, 2, 2)
    for _ in range(3):
        ql.update(1, 0, 0.0, 0)
    ql.select(1)  # selecting is not acting: t_A counts updates
    assert ql.visits(1) == 3 and ql.visits(0) == 0
    assert ql.temperature(1) == pytest.approx(100 * math.exp(-0.006))
    assert ql.temperature(0) == 100.0
    assert make(QLearning, exploration=EpsilonGreedy(0.1)).temperature(0) is None


def softmax(row, t):
    z = np.asarray(row, dtype=float) / t
    z = np.exp(z - z.max())
    return z / z.sum()


def test_boltzmann_selection_frequencies_match_the_softmax():
    b = Boltzmann(t0=0.7, dr=0.0)
    row = [0.0, 1.0, 2.0, -1.0, 0.5]
    expected = softmax(row, 0.7)
    np.testing.assert_allclose(b.probabilities(row, 12), expected, rtol=1e-12)
    uniform = RandomBlocks(np.random.default_rng(11)).uniform
    n = 50_000
    counts = np.bincount([b.select(row, 12, uniform) for _ in range(n)], minlength=5)
    assert stats.chisquare(counts, expected * n).pvalue > P_MIN


def test_learner_select_samples_the_softmax_of_its_own_row():
    learner = make(QLearning, 2, 4, exploration=Boltzmann(t0=0.5, dr=-0.1, t_min=0.3), seed=5)
    for a, r in enumerate([0.2, -0.4, 0.6, 0.1]):
        learner.update(1, a, r, 0, terminal=True)
    t = learner.temperature(1)
    assert t == pytest.approx(max(0.3, 0.5 * math.exp(-0.4)))
    n = 40_000
    counts = np.bincount([learner.select(1) for _ in range(n)], minlength=4)
    assert stats.chisquare(counts, softmax(learner.q[1], t) * n).pvalue > P_MIN


def test_boltzmann_is_stable_with_huge_q_values():
    b = Boltzmann(t0=0.1, dr=0.0)
    row = [1e308, -1e308, 1e308, 0.0]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        p = b.probabilities(row, 0)
        uniform = RandomBlocks(np.random.default_rng(0)).uniform
        picks = {b.select(row, 0, uniform) for _ in range(2000)}
    assert p == [0.5, 0.0, 0.5, 0.0]
    assert picks == {0, 2}


finite = st.floats(allow_nan=False, allow_infinity=False)


@pytest.mark.slow
@settings(max_examples=300, deadline=None)
@given(
    st.lists(finite, min_size=1, max_size=10),
    st.floats(1e-6, 1e6),
    st.sampled_from([0.0, 0.5, 1.0 - 2.0**-53]),
)
def test_boltzmann_probabilities_are_a_distribution(row, t, u):
    b = Boltzmann(t0=t, dr=0.0, t_min=1e-9)
    p = b.probabilities(row, 0)
    assert all(0.0 <= x <= 1.0 for x in p)
    assert math.fsum(p) == pytest.approx(1.0, abs=1e-12)
    assert p[row.index(max(row))] == max(p)
    a = b.select(row, 0, lambda: u)
    assert 0 <= a < len(row)
    assert math.exp((row[a] - max(row)) * (1.0 / t)) > 0.0  # never an action of weight 0


def test_epsilon_greedy_frequencies():
    e = EpsilonGreedy(0.2)
    row = [0.0, 1.0, 1.0, 0.5]
    expected = [0.05, 0.45, 0.45, 0.05]  # ε/4 each, plus (1 − ε)/2 for each of the tied greedy
    assert e.probabilities(row, 0) == pytest.approx(expected)
    uniform = RandomBlocks(np.random.default_rng(3)).uniform
    n = 40_000
    counts = np.bincount([e.select(row, 0, uniform) for _ in range(n)], minlength=4)
    assert stats.chisquare(counts, np.array(expected) * n).pvalue > P_MIN
    assert {EpsilonGreedy(0.0).select([0.0, 2.0, 1.0], 0, uniform) for _ in range(100)} == {1}
