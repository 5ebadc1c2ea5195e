"""Dyna-Q+'s model and planning (docs/model.md §7), by hand and by chi-square and KS tests at
p > 1e-3 with fixed seeds: planning backups, eligible pairs drawn uniformly, planned next states
and rewards, the exploration bonus and its bounded table, untried actions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from learner_helpers import P_MIN, make
from scipy import stats

from minisim.learners import TERMINAL, Constant, DynaQPlus, QLambda, Update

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
