"""Q-learning's and Watkins Q(λ)'s updates calculated by hand (docs/model.md §7; γ = 0.8 and
α = 1/n unless a test says otherwise, the numbers in comments), and two properties: Q(λ) with
λ = 0 is Q-learning, and every learner's row-max cache is the table's."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from learner_helpers import make

from minisim.learners import Constant, DynaQPlus, QLambda, QLearning, Update

# -- Q-learning -----------------------------------------------------------------------------


def test_q_learning_hand_calculated():
    ql = make(QLearning, 2, 2)
    # α = 1, δ = 1 + 0.8·0 − 0
    assert ql.update(0, 1, 1.0, 1) == Update(0.0, 1.0, 1.0, 1.0, 0)
    # α = 1, δ = 2 + 0.8·max(0, 1) − 0 = 2.8
    u = ql.update(1, 0, 2.0, 0)
    assert u == pytest.approx(Update(0.0, 2.8, 1.0, 2.8, 0))
    # n(0,1) = 2 → α = 1/2; δ = 0 + 0.8·2.8 − 1 = 1.24; Q = 1 + 0.62
    u = ql.update(0, 1, 0.0, 1)
    assert u == pytest.approx(Update(1.0, 1.62, 0.5, 1.24, 0))
    # self-loop: α = 1/3; δ = −1 + 0.8·1.62 − 1.62 = −1.324; Q = 1.62 − 0.441333…
    u = ql.update(0, 1, -1.0, 0)
    assert u == pytest.approx(Update(1.62, 1.62 - 1.324 / 3, 1 / 3, -1.324, 0))
    # terminal: no bootstrap; α = 1/2; δ = 0.5 − 2.8 = −2.3; Q = 2.8 − 1.15
    u = ql.update(1, 0, 0.5, 0, terminal=True)
    assert u == pytest.approx(Update(2.8, 1.65, 0.5, -2.3, 0))
    np.testing.assert_allclose(ql.q, [[0.0, 1.62 - 1.324 / 3], [1.65, 0.0]])
    assert ql.counts.tolist() == [[0, 3], [2, 0]]
    assert (ql.visits(0), ql.visits(1)) == (3, 2)
    assert (ql.real_updates, ql.planning_updates) == (5, 0)
    assert ql.greedy_policy() == [1, 0]


def test_q_is_a_copy_and_ties_go_to_the_lowest_index():
    ql = make(QLearning, 2, 3)
    assert ql.greedy_policy() == [0, 0]
    q = ql.q
    assert q.shape == (2, 3) and q.dtype == np.float64
    q[0, 2] = 99.0
    assert ql.value(0, 2) == 0.0 and ql.greedy(0) == 0
    ql.update(0, 2, 1.0, 1)
    ql.update(0, 1, 1.0, 1)
    assert ql.greedy(0) == 1  # Q(0,·) = [0, 1, 1]: tie between 1 and 2


def test_q_init_is_the_initial_value():
    ql = make(QLearning, 2, 2, q_init=1.0)  # D-15: the Maggie reading
    assert ql.q.tolist() == [[1.0, 1.0], [1.0, 1.0]] and ql.max_value(1) == 1.0
    # δ = 0 + 0.8·1 − 1
    assert ql.update(0, 0, 0.0, 1).td_error == pytest.approx(-0.2)


# -- Watkins Q(λ) ---------------------------------------------------------------------------


def test_q_lambda_traces_accumulate_decay_and_are_cut_by_a_non_greedy_action():
    ql = make(QLambda, 3, 2, lam=0.5)  # γλ = 0.4
    # δ = 1; Q(0,0) = 1; e(0,0) → 0.4
    ql.update(0, 0, 1.0, 1)
    assert ql.value(0, 0) == 1.0 and ql.trace(0, 0) == pytest.approx(0.4)
    # a = 0 greedy in s = 1 (tie at 0): no cut. δ = 0.5; Q(1,0) = 0.5; Q(0,0) += 0.5·0.4·1
    ql.update(1, 0, 0.5, 2)
    np.testing.assert_allclose(ql.q, [[1.2, 0], [0.5, 0], [0, 0]])
    np.testing.assert_allclose(ql.traces, [[0.16, 0], [0.4, 0], [0, 0]])
    # tie again: δ = 1 + 0.8·1.2 = 1.96; Q(1,0) += 1.96·0.4; Q(0,0) += 1.96·0.16
    u = ql.update(2, 1, 1.0, 0)
    assert u.td_error == pytest.approx(1.96)
    np.testing.assert_allclose(ql.q, [[1.5136, 0], [1.284, 0], [0, 1.96]])
    np.testing.assert_allclose(ql.traces, [[0.064, 0], [0.16, 0], [0, 0.4]])
    # a = 1 in s = 0 is not greedy (Q(0,·) = [1.5136, 0]): every trace is cut before e(0,1) += 1.
    # δ = 0 + 0.8·1.284 − 0 moves only Q(0,1).
    u = ql.update(0, 1, 0.0, 1)
    assert u == pytest.approx(Update(0.0, 1.0272, 1.0, 1.0272, 0))
    np.testing.assert_allclose(ql.q, [[1.5136, 1.0272], [1.284, 0], [0, 1.96]])
    np.testing.assert_allclose(ql.traces, [[0, 0.4], [0, 0], [0, 0]])


@pytest.mark.parametrize("tie", [True, False])
def test_q_lambda_a_tie_for_the_max_counts_as_greedy(tie):
    ql = make(QLambda, 3, 2, lam=0.5)
    ql.update(1, 0, 1.0, 0, terminal=True)  # Q(1,0) = 1, traces cleared
    ql.update(1, 1, 1.0 if tie else 0.0, 0, terminal=True)  # Q(1,1) = 1 (tie) or 0
    assert ql.traces.sum() == 0.0
    ql.update(0, 0, 0.0, 1)  # δ = 0.8·1; Q(0,0) = 0.8; e(0,0) → 0.4
    assert ql.value(0, 0) == pytest.approx(0.8)
    # Now a = 1 in s = 1. n(1,1) = 2, α = 1/2.
    # tie: greedy, no cut: δ = 0 + 0 − 1 = −1; Q(1,1) = 0.5; Q(0,0) = 0.8 − 0.4 = 0.4
    # not greedy: cut; δ = 0 − 0 = 0 and Q(0,0) stays 0.8
    ql.update(1, 1, 0.0, 2)
    assert ql.value(0, 0) == pytest.approx(0.4 if tie else 0.8)
    assert ql.trace(0, 0) == pytest.approx(0.16 if tie else 0.0)
    assert ql.trace(1, 1) == pytest.approx(0.4)


def test_q_lambda_traced_pair_moves_with_its_own_alpha():
    """D-10: a traced pair uses α = 1/n of its own count, which only its executions raise."""
    ql = make(QLambda, 2, 2, lam=0.5)
    ql.update(0, 0, 1.0, 0)  # α = 1, δ = 1: Q(0,0) = 1, e → 0.4
    # greedy; n(0,0) = 2, α = 1/2; δ = 2 + 0 − 1 = 1; accumulating e = 0.4 + 1 = 1.4
    ql.update(0, 0, 2.0, 1)
    assert ql.value(0, 0) == pytest.approx(1.7) and ql.trace(0, 0) == pytest.approx(0.56)
    # (1,0): α = 1, δ = 1; (0,0) moves by δ·e·α(0,0) = 1·0.56·0.5, not by α(1,0) = 1
    u = ql.update(1, 0, 1.0, 1)
    assert (u.alpha, u.q_after) == (1.0, 1.0)
    assert ql.value(0, 0) == pytest.approx(1.98)
    assert ql.count(0, 0) == 2 and ql.alpha(0, 0) == 0.5


def test_q_lambda_terminal_and_end_episode_clear_traces():
    ql = make(QLambda, 2, 2, lam=0.9)
    ql.update(0, 0, 1.0, 1)
    ql.update(1, 0, 1.0, 0, terminal=True)
    assert ql.traces.sum() == 0.0
    ql.update(0, 0, 1.0, 1)
    assert ql.traces.sum() > 0.0
    ql.end_episode()
    assert ql.traces.sum() == 0.0


transitions = st.lists(
    st.tuples(
        st.integers(0, 3),
        st.integers(0, 2),
        st.floats(-10, 10, allow_nan=False),
        st.integers(0, 3),
        st.booleans(),
    ),
    max_size=60,
)


@pytest.mark.slow
@settings(max_examples=200, deadline=None)
@given(transitions)
def test_q_lambda_with_lambda_zero_is_q_learning(seq):
    ql = make(QLearning, 4, 3)
    lam0 = make(QLambda, 4, 3, lam=0.0)
    dyna0 = make(DynaQPlus, 4, 3, lam=0.0, planning_steps=0)
    for s, a, r, s2, terminal in seq:
        u = ql.update(s, a, r, s2, terminal)
        assert lam0.update(s, a, r, s2, terminal) == u
        assert dyna0.update(s, a, r, s2, terminal) == u
    assert np.array_equal(ql.q, lam0.q) and np.array_equal(ql.q, dyna0.q)


@pytest.mark.slow
@settings(max_examples=100, deadline=None)
@given(transitions, st.integers(0, 2**32 - 1))
def test_row_max_cache_is_exact(seq, seed):
    """Every learner reads max_a Q(s2, a) from a cache; it must equal the table's row max."""
    learners = [
        make(QLearning, 4, 3),
        make(QLambda, 4, 3, lam=0.9),
        make(DynaQPlus, 4, 3, seed=seed, lam=0.9, planning_steps=7, min_samples=1),
        make(
            DynaQPlus,
            4,
            3,
            seed=seed,
            step_size=Constant(0.5),
            kappa=0.1,
            plan_untried=True,
            min_samples=2,
        ),
    ]
    for s, a, r, s2, terminal in seq:
        for learner in learners:
            learner.update(s, a, r, s2, terminal)
    for learner in learners:
        assert [learner.max_value(s) for s in range(4)] == learner.q.max(axis=1).tolist()
