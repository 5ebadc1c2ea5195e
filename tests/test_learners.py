"""What every learner shares: the same seed gives the same Q table and another seed another,
the random stream's blocks are the generator's, step sizes, parameters refused, the update
record's fields, and the Q rows as a snapshot record holds them."""

from __future__ import annotations

import numpy as np
import pytest
from learner_helpers import make

from minisim.learners import (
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
