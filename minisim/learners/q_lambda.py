"""Watkins's Q(λ) with accumulating traces (paper Eq. 5-6; Sutton & Barto §12.10, 1st ed. §7.6)."""

from __future__ import annotations

import numpy as np

from .base import TabularLearner, Update, _tuple_new
from .exploration import Exploration
from .step_size import StepSize

# Traces shrink by γλ per step and only reach exactly 0.0 by underflow (~1 660 steps at γλ = 0.64),
# so dropping zero entries every this many updates only bounds the dict; it never changes Q.
SWEEP_EVERY = 1024


class QLambda(TabularLearner):
    """Watkins's Q(λ): one TD error per real step, shared by every traced pair.

    Per real step (s, a, r, s2)::

        δ = r + γ max_a' Q(s2, a') - Q(s, a)        (δ = r - Q(s, a) if terminal)
        e(s, a) += 1                                 (accumulating trace)
        Q += δ · e · α                               (elementwise over traced pairs)

    D-10: each traced pair moves with its own α(s', a') = step_size(n(s', a')); only the pair
    taken raises its n. Traces live in a dict {k: e} of the pairs with e != 0, so a step costs
    O(live traces); with mostly exploratory actions the Watkins cut keeps that small.

    **The Watkins cut, deferred.** The textbook decays every trace by γλ after the update if the
    *next* action A' taken in s2 is greedy (ties count as greedy) and zeroes them otherwise. A'
    is not known when :meth:`update` runs (the robot picks it later, and in the shared protocol,
    D-13, another learner picks it), so the decision is moved to where A' shows up:

    * at the end of ``update`` every trace decays by γλ unconditionally;
    * at the start of the next ``update(s, a, ...)``, if ``a`` is not greedy in ``s`` under the
      current Q, every trace is zeroed before ``e(s, a) += 1``.

    Decay-then-zero equals zero and decay-then-keep equals decay, so the traces entering each
    update are exactly the textbook's. "Greedy" is judged against the Q the action was chosen
    against: this learner's Q at the start of the call, which includes any planning done since
    the previous real step (Dyna-Q+). The cut assumes ``s`` is the previous call's ``s2``, as it
    is in a continuing task. A terminal step clears the traces (the episode is over).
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
    ) -> None:
        super().__init__(
            n_states,
            n_actions,
            gamma=gamma,
            step_size=step_size,
            exploration=exploration,
            rng=rng,
            q_init=q_init,
        )
        if not 0.0 <= lam <= 1.0:
            raise ValueError(f"lam must be in [0, 1], got {lam}")
        self.lam = float(lam)
        self._decay = self.gamma * self.lam
        self._traces: dict[int, float] = {}

    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> Update:
        k, before, alpha, delta = self._learn(s, a, r, s2, terminal)
        return _tuple_new(Update, (before, self._q[k], alpha, delta, 0))

    def _learn(
        self, s: int, a: int, r: float, s2: int, terminal: bool
    ) -> tuple[int, float, float, float]:
        """The real-step update; returns (k, Q(s,a) before, α(s,a), δ)."""
        q = self._q
        rowmax = self._rowmax
        k = s * self.n_actions + a
        traces = self._traces
        if traces and q[k] < rowmax[s]:
            traces.clear()  # Watkins cut: the action now taken is not greedy (see class doc)
        # A real execution (D-10): n(s,a) += 1, α(s,a) = step_size(n), t_A(s) += 1.
        n = self._n[k] + 1
        self._n[k] = n
        alphas = self._alpha
        alpha = alphas[k] = 1.0 / n if self._inverse_count else self._step_size(n)
        self._visits[s] += 1
        self.real_updates += 1
        before = q[k]
        delta = (r if terminal else r + self.gamma * rowmax[s2]) - before
        traces[k] = traces.get(k, 0.0) + 1.0
        state_of = self._state_of
        decay = self._decay
        # Every traced entry moves in the direction of δ (e > 0, α > 0), which keeps the row-max
        # cache cheap: rising entries can only raise a max; falling ones can only lower it if
        # they were the max, and those rows are rescanned once after the loop.
        if delta >= 0.0:
            for j, e in traces.items():
                new = q[j] = q[j] + delta * e * alphas[j]
                traces[j] = e * decay  # same keys, so mutating values while iterating is safe
                sj = state_of[j]
                if new > rowmax[sj]:
                    rowmax[sj] = new
        else:
            fallen = []
            for j, e in traces.items():
                old = q[j]
                q[j] = old + delta * e * alphas[j]
                traces[j] = e * decay
                sj = state_of[j]
                if old == rowmax[sj]:
                    fallen.append(sj)
            for sj in fallen:
                self._rescan(sj)
        if terminal or decay == 0.0:
            traces.clear()
        elif self.real_updates % SWEEP_EVERY == 0:
            self._traces = {j: e for j, e in traces.items() if e != 0.0}
        return k, before, alpha, delta

    def end_episode(self) -> None:
        """Clear every trace (Q and counts stay)."""
        self._traces.clear()

    def trace(self, state: int, action: int) -> float:
        """e(state, action) as it will enter the next update if no Watkins cut happens."""
        return self._traces.get(state * self.n_actions + action, 0.0)

    @property
    def traces(self) -> np.ndarray:
        """All traces as a fresh (n_states, n_actions) float64 array."""
        out = np.zeros(self.n_states * self.n_actions)
        for j, e in self._traces.items():
            out[j] = e
        return out.reshape(self.n_states, self.n_actions)
