"""Dyna-Q+ (paper §III-D/E): Q(λ) on real steps, plus planning from a learnt model."""

from __future__ import annotations

import math
from bisect import bisect_right
from collections.abc import Callable

import numpy as np

from .base import Update, _tuple_new
from .exploration import Exploration
from .model import TERMINAL, Model
from .q_lambda import QLambda
from .step_size import InverseCount, StepSize

#: Called once per planning backup with (s, a, model reward r, bonus κ√τ, s2 or TERMINAL).
PlanningHook = Callable[[int, int, float, float, int], None]


class DynaQPlus(QLambda):
    """Real step: the Q(λ) update, then the model learns the transition, then planning.

    Each of the ``planning_steps`` planning steps (paper: n = 10):

    1. picks an eligible pair (>= ``min_samples`` real samples, paper: 5) uniformly at random;
       with none eligible there is no planning;
    2. draws ``r ~ Normal(mean, std)`` of the pair's real rewards (std 0 gives the mean);
    3. draws ``s2`` with probability count(s,a→s2) / count(s,a);
    4. adds the bonus ``κ·sqrt(τ)``, τ = real steps since the pair was last taken (D-11, Sutton's
       Dyna-Q+; ``kappa=0`` turns it off);
    5. applies a *one-step* Q-learning backup (D-12: traces belong to the real trajectory, so
       planning neither reads nor touches them) with α = step_size(n(s,a)), where the backup
       first raises n(s,a) (D-10; ``count_planning=False`` leaves n to real executions).

    ``plan_untried=True`` adds Sutton & Barto's footnote to Dyna-Q+ (see :class:`~.model.Model`):
    untried actions of states acted in are planned as self-loops with reward 0. The textbook
    shortcut maze needs it; the paper does not describe it, so it is off by default.

    With ``lam=0, min_samples=1, kappa=0`` this is the textbook Dyna-Q (Sutton & Barto §8.2).
    Planning changes Q between real steps, so the next Watkins greedy check (see
    :class:`~.q_lambda.QLambda`) is judged against the planned Q, which is the Q the next action
    was chosen against.
    """

    def __init__(
        self,
        n_states: int,
        n_actions: int,
        *,
        gamma: float,
        step_size: StepSize,
        exploration: Exploration,
        rng: np.random.Generator,
        q_init: float = 0.0,
        lam: float = 0.8,
        planning_steps: int = 10,
        min_samples: int = 5,
        kappa: float = 0.001,
        count_planning: bool = True,
        plan_untried: bool = False,
        planning_hook: PlanningHook | None = None,
    ) -> None:
        super().__init__(
            n_states,
            n_actions,
            gamma=gamma,
            step_size=step_size,
            exploration=exploration,
            rng=rng,
            q_init=q_init,
            lam=lam,
        )
        if planning_steps < 0:
            raise ValueError(f"planning_steps must be >= 0, got {planning_steps}")
        if kappa < 0.0:
            raise ValueError(f"kappa must be >= 0, got {kappa}")
        self.planning_steps = planning_steps
        self.kappa = float(kappa)
        self.count_planning = count_planning
        self.planning_hook = planning_hook
        self.model = Model(n_states, n_actions, min_samples=min_samples, plan_untried=plan_untried)

    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> Update:
        k, before, alpha, delta = self._learn(s, a, r, s2, terminal)
        self.model.add(s, a, r, s2, terminal)
        done = self._plan()
        return _tuple_new(Update, (before, self._q[k], alpha, delta, done))

    def _plan(self) -> int:
        """Run the planning steps; return how many backups were made (0 if nothing plannable)."""
        model = self.model
        plannable = model.plannable
        n_plannable = len(plannable)
        steps = self.planning_steps
        if not n_plannable or not steps:
            return 0
        # Everything the loop touches, bound to locals: this loop is the simulator's hot spot.
        q = self._q
        rowmax = self._rowmax
        state_of = self._state_of
        rescan = self._rescan
        n_a = self.n_actions
        gamma = self.gamma
        kappa = self.kappa
        uniform = self._random.uniform
        normal = self._random.normal
        mean = model.reward_mean
        std = model.reward_std
        samples = model.samples
        outcomes = model.outcomes
        outcome_cdf = model.outcome_cdf
        last_taken = model.last_taken
        now = model.steps
        counts = self._n
        alphas = self._alpha
        step_size = self.step_size
        inverse_count = type(step_size) is InverseCount  # inline 1/n: saves a call per backup
        count_planning = self.count_planning
        hook = self.planning_hook
        sqrt = math.sqrt
        for _ in range(steps):
            k = plannable[int(uniform() * n_plannable)]
            r = mean[k]  # 0.0 for an untried pair (plan_untried)
            sd = std[k]
            if sd:
                r += sd * normal()
            outs = outcomes[k]
            n_outs = len(outs)
            if n_outs == 1:
                s2 = outs[0]
            elif n_outs:
                # P(outcome i) = count_i / samples: the first cumulative count above u * samples.
                s2 = outs[bisect_right(outcome_cdf[k], uniform() * samples[k])]
            else:
                s2 = state_of[k]  # untried pair (plan_untried): back to the same state
            bonus = kappa * sqrt(now - last_taken[k]) if kappa else 0.0
            target = r + bonus if s2 == TERMINAL else r + bonus + gamma * rowmax[s2]
            if count_planning:
                n = counts[k] + 1
                counts[k] = n
                alpha = alphas[k] = 1.0 / n if inverse_count else step_size(n)
            else:
                alpha = alphas[k]
            old = q[k]
            new = q[k] = old + alpha * (target - old)
            s = state_of[k]
            m = rowmax[s]
            if new >= m:
                rowmax[s] = new
            elif old == m:
                rescan(s)
            if hook is not None:
                hook(s, k - s * n_a, r, bonus, s2)
        self.planning_updates += steps
        return steps
