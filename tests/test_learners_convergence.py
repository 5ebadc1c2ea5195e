"""Ground truth: on a small random MDP every learner's Q converges to Q* from value iteration.

The MDP: 5 states x 3 actions, stochastic transitions (Dirichlet rows), mean rewards N(0, 1) plus
N(0, 0.5) noise per step, γ = 0.8 (the paper's). The behaviour policy is uniformly random, which
visits every pair ~1 300 times in 20 000 steps; all three learners are off-policy, so their fixed
point is Q* whatever the behaviour.

Step size: α = n^-0.7 (PowerCount), not the paper's 1/n. With α = 1/n and γ = 0.8 Q-learning's
error shrinks only like n^-(1-γ) = n^-0.2 (Even-Dar & Mansour 2003): measured here, 0.4-0.8
after 20 000 steps. That is the paper's schedule being slow, not the code being wrong; ω = 0.7 gives
polynomial convergence and errors of 0.05-0.18 (6 seeds x 3 learners) at 20 000 steps.

Tolerance: 0.3, just under half the MDP's smallest action gap (0.63), so passing it also implies
the greedy policy is optimal (asserted separately anyway). A learner that bootstraps from the
wrong state, drops the discount, mis-weights traces or plans from a wrong model is off by more
than that (Q* ranges over about 1-5).
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np
import pytest

from minisim.learners import Boltzmann, DynaQPlus, PowerCount, QLambda, QLearning

N_S, N_A, GAMMA = 5, 3, 0.8
STEPS = 20_000
TOLERANCE = 0.3


def random_mdp(seed: int = 2):
    rng = np.random.default_rng(seed)
    p = rng.dirichlet(np.ones(N_S), size=(N_S, N_A))
    r = rng.normal(0.0, 1.0, (N_S, N_A))
    return p, r


def q_star(p: np.ndarray, r: np.ndarray) -> np.ndarray:
    q = np.zeros((N_S, N_A))
    for _ in range(400):  # contraction 0.8^400 ~ 1e-39
        q = r + GAMMA * p @ q.max(axis=1)
    return q


def drive(learner, p, r, seed: int):
    rng = np.random.default_rng(seed)
    actions = rng.integers(N_A, size=STEPS).tolist()
    uniforms = rng.random(STEPS).tolist()
    noise = rng.normal(0.0, 0.5, STEPS).tolist()
    cdf = np.cumsum(p, axis=2)
    cdf[..., -1] = 1.0
    cdf = cdf.tolist()
    means = r.tolist()
    s = 0
    for t in range(STEPS):
        a = actions[t]
        s2 = bisect_right(cdf[s][a], uniforms[t])
        learner.update(s, a, means[s][a] + noise[t], s2)
        s = s2
    return learner


def build(kind: str):
    common = dict(
        gamma=GAMMA,
        step_size=PowerCount(0.7),
        exploration=Boltzmann(),
        rng=np.random.default_rng(1),
    )
    if kind == "q_learning":
        return QLearning(N_S, N_A, **common)
    if kind == "q_lambda":
        return QLambda(N_S, N_A, lam=0.8, **common)
    return DynaQPlus(N_S, N_A, lam=0.8, kappa=0.0, **common)  # n = 10, min_samples = 5


def test_the_mdp_has_clear_action_gaps():
    q = q_star(*random_mdp())
    top2 = np.sort(q, axis=1)[:, -2:]
    assert (top2[:, 1] - top2[:, 0]).min() > 2 * TOLERANCE


@pytest.mark.parametrize("kind", ["q_learning", "q_lambda", "dyna_q_plus"])
@pytest.mark.parametrize("seed", [0, 1])
def test_learner_converges_to_q_star(kind, seed):
    p, r = random_mdp()
    target = q_star(p, r)
    learner = drive(build(kind), p, r, seed)
    error = np.abs(learner.q - target).max()
    assert error < TOLERANCE, f"{kind}: max |Q - Q*| = {error:.3f}\n{learner.q}\n{target}"
    assert learner.greedy_policy() == target.argmax(axis=1).tolist()
