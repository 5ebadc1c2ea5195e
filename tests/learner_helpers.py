"""A learner built for the learner tests (test_learners*.py): γ = 0.8, α = 1/n and Boltzmann
exploration unless a test says otherwise; P_MIN, the p-value every statistical test must pass."""

from __future__ import annotations

import numpy as np

from minisim.learners import Boltzmann, InverseCount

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
