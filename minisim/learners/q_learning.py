"""One-step Q-learning (paper Eq. 3-4): off-policy TD(0)."""

from __future__ import annotations

from .base import TabularLearner, Update, _tuple_new


class QLearning(TabularLearner):
    """``Q(s,a) += α(s,a) * (r + γ max_a' Q(s2,a') - Q(s,a))``; only the pair taken moves."""

    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> Update:
        q = self._q
        k = s * self.n_actions + a
        # A real execution (D-10): n(s,a) += 1, α(s,a) = step_size(n), t_A(s) += 1.
        n = self._n[k] + 1
        self._n[k] = n
        alpha = self._alpha[k] = 1.0 / n if self._inverse_count else self._step_size(n)
        self._visits[s] += 1
        self.real_updates += 1
        before = q[k]
        rowmax = self._rowmax
        delta = (r if terminal else r + self.gamma * rowmax[s2]) - before
        after = q[k] = before + alpha * delta
        m = rowmax[s]
        if after >= m:
            rowmax[s] = after
        elif before == m:
            self._rescan(s)
        return _tuple_new(Update, (before, after, alpha, delta, 0))
