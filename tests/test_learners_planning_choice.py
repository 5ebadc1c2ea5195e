"""D-17: which pair a Dyna-Q+ planning step backs up (``planning_choice``, docs/model.md §7).

``uniform`` (default): a pair drawn uniformly among the eligible ones (its statistics are in
test_learners_dyna.py). ``boltzmann``: a state drawn uniformly among those with an eligible pair,
then its action by the learner's exploration rule over that state's eligible actions only.
Statistical checks use fixed seeds and chi-square tests at p > 1e-3, as in test_learners_dyna.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import stats

from minisim.learners import (
    PLANNING_CHOICES,
    Boltzmann,
    Constant,
    DynaQPlus,
    EpsilonGreedy,
    InverseCount,
)

P_MIN = 1e-3


def dyna(choice=None, *, exploration=None, step_size=None, seed=0, **kw):
    extra = {} if choice is None else {"planning_choice": choice}
    return DynaQPlus(
        3,
        4,
        gamma=0.8,
        step_size=step_size or InverseCount(),
        exploration=exploration or Boltzmann(),
        rng=np.random.default_rng(seed),
        **extra,
        **kw,
    )


def test_the_choices_and_the_default():
    assert PLANNING_CHOICES == ("uniform", "boltzmann")
    assert dyna().planning_choice == "uniform"
    with pytest.raises(ValueError, match="planning_choice"):
        dyna("softmax")


def test_uniform_spelled_out_is_the_default_to_the_bit():
    rng = np.random.default_rng(5)
    steps = [
        (int(s), int(a), float(r), int(s2))
        for s, a, r, s2 in zip(
            rng.integers(3, size=3000),
            rng.integers(4, size=3000),
            rng.normal(size=3000),
            rng.integers(3, size=3000),
            strict=True,
        )
    ]
    default, spelled = dyna(seed=1), dyna("uniform", seed=1)
    for step in steps:
        assert default.update(*step) == spelled.update(*step)
    assert default.q.tobytes() == spelled.q.tobytes()
    assert default.counts.tolist() == spelled.counts.tolist()


class Recorder:
    def __init__(self):
        self.picks = []

    def __call__(self, s, a, r, bonus, s2):
        self.picks.append((s, a))


def frozen_q_learner(exploration, seed=3):
    """Eligible pairs (0,0), (0,1), (0,3) and (1,2); state 2 never acted in. Q(0,·) is set to
    (1, 0, 5, -1), so the best action of state 0 (2) is *not* eligible. α = 1e-9: neither the
    real steps nor the backups move Q by more than ~1e-8, so the distribution stays put."""
    hook = Recorder()
    learner = dyna(
        "boltzmann",
        exploration=exploration,
        step_size=Constant(1e-9),
        seed=seed,
        min_samples=1,
        kappa=0.0,
        planning_hook=hook,
    )
    for s, a, s2 in [(0, 0, 1), (0, 1, 1), (0, 3, 1), (1, 2, 0)]:
        learner.update(s, a, 0.0, s2)
    for a, value in enumerate((1.0, 0.0, 5.0, -1.0)):
        learner._q[a] = value  # white-box: a hand-set row (the row-max cache rescanned below)
    learner._rescan(0)
    hook.picks.clear()
    return learner, hook


def test_boltzmann_choice_draws_states_uniformly_then_the_softmax_of_eligible_actions():
    # T = t0 · exp(dr · t_A) = 1 whatever t_A: the softmax of (1, 0, -1) over actions 0, 1, 3.
    learner, hook = frozen_q_learner(Boltzmann(t0=1.0, dr=0.0))
    for _ in range(4000):
        learner.update(1, 2, 0.0, 0)  # 10 backups each: 40 000 picks
    assert len(hook.picks) == 40_000
    by_state = [sum(1 for s, _ in hook.picks if s == k) for k in range(3)]
    assert by_state[2] == 0  # no eligible pair: never drawn
    assert stats.chisquare(by_state[:2]).pvalue > P_MIN  # states 0 and 1 equally likely
    in_0 = [a for s, a in hook.picks if s == 0]
    assert 2 not in in_0  # the best action, ineligible, is never backed up
    weights = [math.exp(q) for q in (1.0, 0.0, -1.0)]
    expected = [w / sum(weights) * len(in_0) for w in weights]
    observed = [in_0.count(a) for a in (0, 1, 3)]
    assert stats.chisquare(observed, expected).pvalue > P_MIN
    assert set(a for s, a in hook.picks if s == 1) == {2}


def test_boltzmann_choice_uses_the_temperature_of_the_state():
    # t_A(0) = 3 real actions: T = 2 · exp(ln(1/2) / 3 · 3) = 1, so the same softmax as above,
    # while state 1 (t_A grows) is irrelevant: one eligible action.
    learner, hook = frozen_q_learner(Boltzmann(t0=2.0, dr=math.log(0.5) / 3, t_min=0.01))
    assert learner.temperature(0) == pytest.approx(1.0)
    for _ in range(4000):
        learner.update(1, 2, 0.0, 0)
    in_0 = [a for s, a in hook.picks if s == 0]
    weights = [math.exp(q) for q in (1.0, 0.0, -1.0)]
    expected = [w / sum(weights) * len(in_0) for w in weights]
    assert stats.chisquare([in_0.count(a) for a in (0, 1, 3)], expected).pvalue > P_MIN


def test_boltzmann_choice_follows_the_learners_exploration_rule():
    # ε-greedy with ε = 0: always the greedy action *among the eligible ones* (0, not 2).
    learner, hook = frozen_q_learner(EpsilonGreedy(0.0))
    for _ in range(100):
        learner.update(1, 2, 0.0, 0)
    assert {a for s, a in hook.picks if s == 0} == {0}


def test_boltzmann_choice_backs_up_as_uniform_does():
    # One eligible pair: both choices back it up, with the same one-step target (D-12).
    for choice in PLANNING_CHOICES:
        learner = DynaQPlus(
            1,
            1,
            gamma=0.8,
            step_size=InverseCount(),
            exploration=Boltzmann(),
            rng=np.random.default_rng(0),
            lam=0.0,
            min_samples=1,
            planning_steps=1,
            kappa=0.0,
            planning_choice=choice,
        )
        # real: α = 1 → Q = 1; planning: target 1 + 0.8 · 1, α = 1/2 → Q = 1.4.
        assert learner.update(0, 0, 1.0, 0).q_after == pytest.approx(1.4)
        assert (learner.real_updates, learner.planning_updates) == (1, 1)


def test_boltzmann_choice_sees_pairs_as_soon_as_they_become_eligible():
    hook = Recorder()
    learner = dyna("boltzmann", min_samples=2, planning_hook=hook, seed=1)
    for _ in range(2):
        learner.update(0, 1, 1.0, 0)
    assert set(hook.picks) == {(0, 1)}
    learner.update(2, 3, 0.5, 0)  # one sample: not eligible yet
    hook.picks.clear()
    learner.update(0, 1, 1.0, 0)
    assert set(hook.picks) == {(0, 1)}
    learner.update(2, 3, 0.5, 0)  # the second: eligible from this step's planning on
    hook.picks.clear()
    for _ in range(20):
        learner.update(0, 1, 1.0, 0)
    assert set(hook.picks) == {(0, 1), (2, 3)}
