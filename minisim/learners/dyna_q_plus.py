"""Dyna-Q+ (paper §III-D/E): Q(λ) on real steps, plus planning from a learnt model."""

from __future__ import annotations

import math
import types
from bisect import bisect_right
from collections.abc import Callable

import numpy as np

from .base import Update, _tuple_new
from .exploration import Exploration
from .model import TERMINAL, Model
from .q_lambda import QLambda
from .step_size import StepSize

#: D-17: how a planning step picks its pair (see :class:`DynaQPlus`).
PLANNING_CHOICES = ("uniform", "boltzmann")

#: Called once per planning backup with (s, a, model reward r, bonus κ√τ, s2 or TERMINAL).
PlanningHook = Callable[[int, int, float, float, int], None]

#: τ up to which κ·sqrt(τ) is read from a table rather than computed (the same product, so the
#: same bits): a fixed size, so the learner's memory does not grow with the run.
BONUS_TABLE = 1 << 14


class DynaQPlus(QLambda):
    """Real step: the Q(λ) update, then the model learns the transition, then planning.

    Each of the ``planning_steps`` planning steps (paper: n = 10):

    1. picks an eligible pair (>= ``min_samples`` real samples, paper: 5); with none eligible
       there is no planning. How (D-17, ``planning_choice``): ``"uniform"`` (default) draws the
       pair uniformly among the eligible ones; ``"boltzmann"`` draws a state uniformly among the
       states that have an eligible pair, then its action by the learner's exploration rule
       (Boltzmann at T(t_A(s)), the temperature of a real selection there) over that state's
       eligible actions only: the Boltzmann distribution conditioned on eligibility, so an
       ineligible action is never drawn and no draw is rejected;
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
        planning_choice: str = "uniform",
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
        if planning_choice not in PLANNING_CHOICES:
            raise ValueError(
                f"planning_choice must be one of {', '.join(PLANNING_CHOICES)}, "
                f"got {planning_choice!r}"
            )
        self.planning_choice = planning_choice
        if planning_choice == "boltzmann":
            # An instance attribute, so the default's update runs exactly the code it ran before
            # D-17 existed (no test per real step on the hot path).
            self._plan = self._plan_boltzmann
        self.planning_steps = planning_steps
        self.kappa = float(kappa)
        self.count_planning = count_planning
        self.planning_hook = planning_hook
        self.model = Model(n_states, n_actions, min_samples=min_samples, plan_untried=plan_untried)
        # κ·sqrt(τ) by τ < BONUS_TABLE, grown by one entry per real step: a list read instead
        # of a sqrt call and a product per backup (the same product, so the same bits).
        self._bonuses: list[float] = []
        # D-17 "boltzmann": the plannable records grouped by state, for plan_version.
        self._by_state: list[list] = []
        self._by_state_version = -1

    # Q(λ)'s real step, as a copy with its own code object. CPython (3.11+) specializes each
    # attribute read in a code object for one type at a time; in the shared protocol a QLambda
    # and a DynaQPlus both run one shared _learn at every step, so each of its ~20 ``self.x``
    # reads would miss and take the generic lookup (~16k instructions per call instead of ~7k).
    _learn = types.FunctionType(
        QLambda._learn.__code__.replace(), QLambda._learn.__globals__, "_learn"
    )

    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> Update:
        k, before, alpha, delta = self._learn(s, a, r, s2, terminal)
        self.model.add(s, a, r, s2, terminal)
        done = self._plan()
        return _tuple_new(Update, (before, self._q[k], alpha, delta, done))

    def _plan(self) -> int:
        """Run the planning steps; return how many backups were made (0 if nothing plannable)."""
        model = self.model
        plan = model.plan
        steps = self.planning_steps
        if not plan or not steps:
            return 0
        # Everything the loop touches, bound to locals: this loop is the simulator's hot spot.
        q = self._q
        rowmax = self._rowmax
        rescan = self._rescan
        n_a = self.n_actions
        gamma = self.gamma
        # A backup takes at most two uniforms and one normal.
        uniforms = self._random.uniforms(2 * steps)
        normals = self._random.normals(steps)
        # A float, so that u * n is a float product (an int operand would take the generic,
        # unspecialised path; converting it first is what float * int does anyway: same bits).
        n_plannable = float(len(plan))
        now = model.steps
        bonuses = self._bonuses
        kappa = self.kappa
        sqrt = math.sqrt
        while len(bonuses) <= now and len(bonuses) < BONUS_TABLE:  # one new τ per real step
            bonuses.append(kappa * sqrt(len(bonuses)))
        counts = self._n
        alphas = self._alpha
        step_size = self._step_size
        inverse_count = self._inverse_count  # inline 1/n: saves a call per backup
        count_planning = self.count_planning
        hook = self.planning_hook
        terminal = TERMINAL
        # math.floor is int() for u * n >= 0, but a plain builtin call: ~25 ns against ~60 ns.
        floor = math.floor
        for _ in range(steps):
            k, s, mean, sd, outs, cdf, samples, last = plan[floor(next(uniforms) * n_plannable)]
            r = mean + sd * next(normals) if sd else mean  # mean 0.0 for an untried pair
            # One next state seen (or the pair's own, if untried): no uniform drawn. Otherwise
            # P(outcome i) = count_i / samples: the first cumulative count above u * samples.
            s2 = outs if cdf is None else outs[bisect_right(cdf, next(uniforms) * samples)]
            try:  # free in CPython 3.11+ unless raised
                bonus = bonuses[now - last]
            except IndexError:  # τ beyond the table
                bonus = kappa * sqrt(now - last)
            target = r + bonus if s2 == terminal else r + bonus + gamma * rowmax[s2]
            if count_planning:
                n = counts[k] + 1
                counts[k] = n
                alpha = alphas[k] = 1.0 / n if inverse_count else step_size(n)
            else:
                alpha = alphas[k]
            old = q[k]
            new = q[k] = old + alpha * (target - old)
            m = rowmax[s]
            if new >= m:
                rowmax[s] = new
            elif old == m:
                rescan(s)
            if hook is not None:
                hook(s, k - s * n_a, r, bonus, s2)
        self.planning_updates += steps
        return steps

    def _plan_boltzmann(self) -> int:
        """D-17's ``boltzmann`` option: as :meth:`_plan`, but each step draws a state uniformly
        among those with a plannable pair, then the action by the exploration rule over that
        state's plannable actions."""
        plan = self.model.plan
        steps = self.planning_steps
        if not plan or not steps:
            return 0
        version = self.model.plan_version
        if self._by_state_version != version:
            # The plannable records by state, states and actions in the order they became
            # plannable; rebuilt only when the plan changed.
            groups: dict[int, list] = {}
            for record in plan:
                groups.setdefault(record[1], []).append(record)
            self._by_state = list(groups.values())
            self._by_state_version = version
        by_state = self._by_state
        q = self._q
        rowmax = self._rowmax
        visits = self._visits
        n_a = self.n_actions
        gamma = self.gamma
        random = self._random
        uniform, normal = random.uniform, random.normal
        select = self.exploration.select
        now = self.model.steps
        bonuses = self._bonuses
        while len(bonuses) <= now and len(bonuses) < BONUS_TABLE:
            bonuses.append(self.kappa * math.sqrt(len(bonuses)))
        counts = self._n
        alphas = self._alpha
        hook = self.planning_hook
        n_states = float(len(by_state))
        for _ in range(steps):
            records = by_state[math.floor(uniform() * n_states)]
            s = records[0][1]
            # The exploration rule on the sub-row of plannable actions (at t_A(s), as a real
            # selection in s would be): Boltzmann restricted to them is Boltzmann conditioned on
            # drawing one of them.
            i = select([q[record[0]] for record in records], visits[s], uniform)
            k, s, mean, sd, outs, cdf, samples, last = records[i]
            r = mean + sd * normal() if sd else mean
            s2 = outs if cdf is None else outs[bisect_right(cdf, uniform() * samples)]
            try:
                bonus = bonuses[now - last]
            except IndexError:  # τ beyond the table
                bonus = self.kappa * math.sqrt(now - last)
            target = r + bonus if s2 == TERMINAL else r + bonus + gamma * rowmax[s2]
            if self.count_planning:
                n = counts[k] + 1
                counts[k] = n
                alphas[k] = 1.0 / n if self._inverse_count else self._step_size(n)
            alpha = alphas[k]
            old = q[k]
            new = q[k] = old + alpha * (target - old)
            m = rowmax[s]
            if new >= m:
                rowmax[s] = new
            elif old == m:
                self._rescan(s)
            if hook is not None:
                hook(s, k - s * n_a, r, bonus, s2)
        self.planning_updates += steps
        return steps
