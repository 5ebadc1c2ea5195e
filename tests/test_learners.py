"""Hand-calculated updates, exploration statistics and the Dyna-Q+ model (docs/model.md §7).

Numbers in comments are the hand calculations; γ = 0.8 and α = 1/n unless a test says otherwise.
Statistical tests use fixed seeds and scipy's chi-square / KS tests at p > 1e-3: a wrong
distribution fails them by many orders of magnitude at these sample sizes.
"""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from minisim.learners import (
    TERMINAL,
    Boltzmann,
    Constant,
    DynaQPlus,
    EpsilonGreedy,
    InverseCount,
    PowerCount,
    QLambda,
    QLearning,
    RandomBlocks,
    Update,
)

P_MIN = 1e-3


def make(
    cls, n_states=3, n_actions=2, *, gamma=0.8, step_size=None, exploration=None, seed=0, **kw
):
    return cls(
        n_states,
        n_actions,
        gamma=gamma,
        step_size=step_size or InverseCount(),
        exploration=exploration or Boltzmann(),
        rng=np.random.default_rng(seed),
        **kw,
    )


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


# -- Dyna-Q+ --------------------------------------------------------------------------------


class Recorder:
    """A planning hook that keeps every backup."""

    def __init__(self):
        self.calls: list[tuple[int, int, float, float, int]] = []

    def __call__(self, s, a, r, bonus, s2):
        self.calls.append((s, a, r, bonus, s2))


def test_planning_backup_hand_calculated():
    """One planning backup: one-step (D-12), α = 1/n with n raised by the backup (D-10)."""
    for count_planning, q_after, n in [(True, 1.4, 2), (False, 1.8, 1)]:
        dq = make(
            DynaQPlus,
            1,
            1,
            lam=0.0,
            min_samples=1,
            planning_steps=1,
            kappa=0.0,
            count_planning=count_planning,
        )
        # real: α = 1, δ = 1 → Q = 1. planning: target = 1 + 0.8·1 = 1.8;
        # counted: α = 1/2 → Q = 1 + 0.4; not counted: α = 1/1 → Q = 1.8
        u = dq.update(0, 0, 1.0, 0)
        assert u == pytest.approx(Update(0.0, q_after, 1.0, 1.0, 1))
        assert dq.count(0, 0) == n and dq.visits(0) == 1
        assert (dq.real_updates, dq.planning_updates) == (1, 1)


def test_pair_with_four_samples_is_never_planned_with_five_it_is():
    hook = Recorder()
    dq = make(DynaQPlus, 2, 2, planning_hook=hook)  # min_samples = 5, n = 10 (paper)
    for _ in range(4):
        assert dq.update(0, 0, 1.0, 1).planning_updates == 0
    assert hook.calls == [] and dq.planning_updates == 0 and dq.model.eligible_pairs() == []
    assert not dq.model.is_eligible(0, 0)
    assert dq.update(0, 0, 1.0, 1).planning_updates == 10
    assert dq.model.eligible_pairs() == [(0, 0)]
    assert [(s, a) for s, a, *_ in hook.calls] == [(0, 0)] * 10
    assert dq.count(0, 0) == 5 + 10 and dq.visits(0) == 5  # D-10: n counts backups, t_A does not


def test_planning_picks_eligible_pairs_uniformly():
    hook = Recorder()
    dq = make(DynaQPlus, 3, 2, seed=4, planning_hook=hook)
    pairs = [(0, 0), (0, 1), (1, 0)]
    for _ in range(5):
        for s, a in pairs:
            dq.update(s, a, 1.0, 2)
    dq.update(2, 1, 0.0, 0)  # 1 sample: never picked
    hook.calls.clear()
    for _ in range(1000):
        for s, a in pairs:
            dq.update(s, a, 1.0, 2)
    picked = [(s, a) for s, a, *_ in hook.calls]
    counts = [picked.count(p) for p in pairs]
    assert sum(counts) == len(picked) == 30_000
    assert stats.chisquare(counts).pvalue > P_MIN


def test_planned_next_state_frequencies_match_the_counts():
    hook = Recorder()
    dq = make(DynaQPlus, 3, 1, seed=9, min_samples=10, planning_steps=30_000, planning_hook=hook)
    outcomes = [1, 2, None, 2, None, None, 1, 2, None, None]  # None: terminal
    for s2 in outcomes:
        dq.update(0, 0, 0.0, 0 if s2 is None else s2, terminal=s2 is None)
    assert dq.model.next_state_counts(0, 0) == {1: 2, 2: 3, TERMINAL: 5}
    drawn = [s2 for *_, s2 in hook.calls]
    counts = [drawn.count(1), drawn.count(2), drawn.count(TERMINAL)]
    assert sum(counts) == 30_000
    assert stats.chisquare(counts, [6_000, 9_000, 15_000]).pvalue > P_MIN


def test_planned_reward_is_normal_with_the_model_mean_and_std():
    hook = Recorder()
    dq = make(DynaQPlus, 2, 1, seed=2, kappa=0.0, planning_steps=20_000, planning_hook=hook)
    rewards = [1.0, 2.0, 3.0, 4.0, 6.0]
    for r in rewards:
        dq.update(0, 0, r, 1)
    mean, std = dq.model.reward_stats(0, 0)
    assert mean == pytest.approx(3.2) and std == pytest.approx(math.sqrt(2.96))  # population std
    assert (mean, std) == pytest.approx((np.mean(rewards), np.std(rewards)))
    drawn = [r for _, _, r, _, _ in hook.calls]
    assert stats.kstest(drawn, stats.norm(mean, std).cdf).pvalue > P_MIN


def test_planned_reward_with_zero_std_is_the_mean():
    hook = Recorder()
    dq = make(DynaQPlus, 2, 1, planning_steps=50, planning_hook=hook)
    for _ in range(5):
        dq.update(0, 0, 0.3, 1)
    assert dq.model.reward_stats(0, 0) == (pytest.approx(0.3), 0.0)
    assert {r for _, _, r, _, _ in hook.calls} == {dq.model.reward_stats(0, 0)[0]}


def test_exploration_bonus_grows_with_tau():
    """D-11: bonus κ·sqrt(τ), τ = real steps since the pair was last taken."""
    seen = []
    dq = make(DynaQPlus, 2, 1, seed=1, kappa=0.01)

    def hook(s, a, r, bonus, s2):
        seen.append((s, bonus, dq.model.tau(s, a)))

    dq.planning_hook = hook
    for _ in range(5):
        dq.update(0, 0, 0.0, 1)
        dq.update(1, 0, 0.0, 0)
    seen.clear()
    for _ in range(200):
        dq.update(1, 0, 0.0, 1)
    old = [(bonus, tau) for s, bonus, tau in seen if s == 0]
    assert old and all(bonus == pytest.approx(0.01 * math.sqrt(tau)) for bonus, tau in old)
    bonuses = [bonus for bonus, _ in old]
    assert bonuses == sorted(bonuses) and bonuses[-1] > bonuses[0] > 0.0
    assert all(bonus == 0.0 for s, bonus, tau in seen if s == 1)  # just taken: τ = 0


def test_exploration_bonus_enters_the_planning_target():
    seen = []
    dq = make(
        DynaQPlus,
        2,
        1,
        step_size=Constant(1.0),
        lam=0.0,
        min_samples=1,
        planning_steps=1,
        kappa=0.5,
        planning_hook=lambda *c: seen.append(c),
    )
    dq.update(0, 0, 0.0, 0, terminal=True)  # step 1
    for t in range(2, 60):
        dq.update(1, 0, 0.0, 0, terminal=True)
        if seen[-1][0] == 0:
            # α = 1, terminal outcome: Q(0,0) = 0 + κ·sqrt(τ), τ = t − 1
            assert dq.value(0, 0) == pytest.approx(0.5 * math.sqrt(t - 1))
    assert any(s == 0 for s, *_ in seen[5:])
    no_bonus = make(DynaQPlus, 2, 1, lam=0.0, min_samples=1, kappa=0.0)
    no_bonus.update(0, 0, 0.0, 0, terminal=True)
    for _ in range(60):
        no_bonus.update(1, 0, 0.0, 0, terminal=True)
    assert no_bonus.q.tolist() == [[0.0], [0.0]]


def test_planning_leaves_traces_to_the_real_trajectory():
    """D-12: with one action (always greedy, never cut) traces follow from the real steps alone."""
    q_lambda = make(QLambda, 3, 1, lam=0.5)
    dyna = make(DynaQPlus, 3, 1, lam=0.5, min_samples=1, planning_steps=50)
    seq = [(0, 1.0, 1), (1, 0.0, 2), (2, -1.0, 0), (0, 1.0, 1), (1, 0.5, 0)]
    for s, r, s2 in seq:
        q_lambda.update(s, 0, r, s2)
        dyna.update(s, 0, r, s2)
    assert dyna.planning_updates == 250
    assert np.array_equal(q_lambda.traces, dyna.traces)
    # γλ = 0.4; a visit at step t has decayed 6 − t times by the end of step 5
    np.testing.assert_allclose(dyna.traces[:, 0], [0.4**5 + 0.4**2, 0.4**4 + 0.4, 0.4**3])


def test_plan_untried_plans_untried_actions_as_self_loops():
    hook = Recorder()
    dq = make(
        DynaQPlus,
        2,
        3,
        lam=0.0,
        min_samples=1,
        plan_untried=True,
        planning_steps=300,
        planning_hook=hook,
    )
    dq.update(0, 1, 1.0, 1)
    assert sorted(dq.model.plannable_pairs()) == [(0, 0), (0, 1), (0, 2)]
    assert dq.model.eligible_pairs() == [(0, 1)]
    for s, a, r, _, s2 in hook.calls:
        assert s == 0 and (r, s2) == ((1.0, 1) if a == 1 else (0.0, 0))
    assert {a for _, a, *_ in hook.calls} == {0, 1, 2}
    two = make(DynaQPlus, 2, 3, min_samples=2, plan_untried=True)
    two.update(0, 1, 1.0, 1)
    assert sorted(two.model.plannable_pairs()) == [(0, 0), (0, 2)]  # (0,1) tried once: not yet
    two.update(0, 1, 1.0, 1)
    assert sorted(two.model.plannable_pairs()) == [(0, 0), (0, 1), (0, 2)]


def test_no_eligible_pair_means_no_planning():
    dq = make(DynaQPlus, 2, 2)
    for s, a in [(0, 0), (0, 1), (1, 0), (1, 1)] * 4:
        assert dq.update(s, a, 1.0, 0).planning_updates == 0
    assert dq.planning_updates == 0


# -- determinism and the random stream ------------------------------------------------------


def drive(learner, steps=400, env_seed=0):
    """The learner acts in a small random MDP (the MDP's own rng is fixed)."""
    env = np.random.default_rng(env_seed)
    n_s, n_a = learner.n_states, learner.n_actions
    p = env.dirichlet(np.ones(n_s), size=(n_s, n_a))
    s = 0
    for _ in range(steps):
        a = learner.select(s)
        s2 = int(env.choice(n_s, p=p[s, a]))
        learner.update(s, a, float(env.normal(a - s % 2, 1.0)), s2)
        s = s2
    return learner.q


@pytest.mark.parametrize(
    "cls, kw", [(QLearning, {}), (QLambda, {}), (DynaQPlus, {}), (DynaQPlus, {"lam": 0.0})]
)
def test_same_seed_same_q_different_seed_different_q(cls, kw):
    explore = Boltzmann(t0=1.0, dr=0.0)
    a = drive(make(cls, 4, 3, exploration=explore, seed=1, **kw))
    b = drive(make(cls, 4, 3, exploration=explore, seed=1, **kw))
    c = drive(make(cls, 4, 3, exploration=explore, seed=2, **kw))
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_random_blocks_are_deterministic_and_match_the_generator():
    blocks = RandomBlocks(np.random.default_rng(5), block=7)
    drawn = [blocks.uniform() for _ in range(20)]
    assert drawn == np.random.default_rng(5).random(21)[:20].tolist()
    normals = RandomBlocks(np.random.default_rng(5), block=4)
    assert [normals.normal() for _ in range(6)] == pytest.approx(
        np.concatenate(
            [
                np.random.default_rng(5).standard_normal(4),
                np.random.default_rng(5).standard_normal(8)[4:6],
            ]
        )
    )


# -- step sizes and validation --------------------------------------------------------------


def test_step_sizes():
    assert [InverseCount()(n) for n in (1, 2, 4)] == [1.0, 0.5, 0.25]
    assert Constant(0.1)(1) == Constant(0.1)(1000) == 0.1
    assert PowerCount(0.5000001)(4) == pytest.approx(0.5)
    assert PowerCount(1.0)(8) == 0.125


@pytest.mark.parametrize(
    "build",
    [
        lambda: Boltzmann(t_min=0.0),
        lambda: Boltzmann(t0=-1.0),
        lambda: EpsilonGreedy(1.5),
        lambda: Constant(0.0),
        lambda: PowerCount(0.5),
        lambda: make(QLambda, lam=1.5),
        lambda: make(QLearning, gamma=1.2),
        lambda: make(DynaQPlus, min_samples=0),
        lambda: make(DynaQPlus, kappa=-1.0),
        lambda: make(DynaQPlus, planning_steps=-1),
    ],
)
def test_invalid_parameters_are_refused(build):
    with pytest.raises(ValueError):
        build()


def test_rng_must_be_a_generator():
    with pytest.raises(TypeError):
        QLearning(
            2,
            2,
            gamma=0.8,
            step_size=InverseCount(),
            exploration=Boltzmann(),
            rng=np.random.RandomState(0),
        )


def test_update_fields():
    assert Update._fields == ("q_before", "q_after", "alpha", "td_error", "planning_updates")


@pytest.mark.slow
@pytest.mark.parametrize("choice", ["uniform", "boltzmann"])
def test_the_bonus_table_is_bounded_and_long_taus_get_the_same_bonus(choice):
    # A pair taken a few times early and never again: its τ passes the table's end, where the
    # bonus is computed instead of read (the same product), and the table stops growing.
    from minisim.learners.dyna_q_plus import BONUS_TABLE

    seen = []
    learner = make(DynaQPlus, kappa=0.25, min_samples=1, planning_choice=choice)

    def hook(s, a, r, bonus, s2):
        tau = learner.model.tau(s, a)
        seen.append(tau)
        assert bonus == learner.kappa * math.sqrt(tau)

    learner.planning_hook = hook
    learner.update(2, 1, 1.0, 2)
    for i in range(BONUS_TABLE + 500):
        learner.update(i % 2, i % 2, 0.5, (i + 1) % 2)
    assert max(seen) > BONUS_TABLE
    assert len(learner._bonuses) == BONUS_TABLE


@pytest.mark.parametrize("cls", [QLearning, QLambda, DynaQPlus])
def test_q_rows_are_the_q_table_as_a_snapshot_record_holds_it(cls):
    learner = make(cls, n_states=4, n_actions=3)
    rng = np.random.default_rng(3)
    for _ in range(40):
        s, a, s2 = int(rng.integers(4)), int(rng.integers(3)), int(rng.integers(4))
        learner.update(s, a, float(rng.normal()), s2)
    assert learner.q_rows() == tuple(map(tuple, learner.q.tolist()))
    assert learner.q_rows() != tuple(map(tuple, np.zeros((4, 3)).tolist()))


def test_a_fixed_policys_q_rows_are_its_indicator_table():
    from minisim.model.policies import FixedPolicy
    from minisim.model.spaces import PAPER_POLICY

    policy = FixedPolicy(PAPER_POLICY)
    assert policy.q_rows() == tuple(map(tuple, policy.q.tolist()))
    assert [row.index(1.0) for row in policy.q_rows()] == list(PAPER_POLICY)
