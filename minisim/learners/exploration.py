"""Action selection from one Q row: Boltzmann with a per-state temperature schedule, ε-greedy.

An exploration strategy sees only the row Q(s,·), t_A(s) (real actions taken so far in s) and a
source of uniforms; it keeps no state, so one instance may serve several learners. Rows are plain
Python lists: for 8 actions, pure Python beats numpy (each numpy call costs ~1 µs on tiny arrays).
"""

from __future__ import annotations

import math
from bisect import bisect_left, bisect_right
from collections.abc import Callable, Sequence
from typing import Protocol

Uniform = Callable[[], float]


class Exploration(Protocol):
    """What a learner needs from an exploration strategy."""

    def select(self, row: Sequence[float], t_a: int, uniform: Uniform) -> int: ...

    def temperature(self, t_a: int) -> float | None: ...


class Boltzmann:
    """Softmax over Q(s,·)/T(s) with ``T(s) = max(t_min, t0 * exp(dr * t_A(s)))`` (paper Eq. 8).

    D-9: the paper's dr = -0.002 gives T = 100·e⁻² ≈ 13.5 at t_A = 1000, not the 0.1 it claims
    (that would need dr ≈ -0.0069); both ``dr`` and ``t_min`` are parameters, defaults as printed.
    The softmax subtracts the row's max before exponentiating, so no Q value or temperature can
    overflow it: the best action always has weight exactly 1.
    """

    __slots__ = ("dr", "t0", "t_min")

    def __init__(self, t0: float = 100.0, dr: float = -0.002, t_min: float = 0.1) -> None:
        if not t0 > 0.0:
            raise ValueError(f"t0 must be > 0, got {t0}")
        if not t_min > 0.0:
            raise ValueError(f"t_min must be > 0 (a zero temperature has no softmax), got {t_min}")
        self.t0 = float(t0)
        self.dr = float(dr)
        self.t_min = float(t_min)

    def temperature(self, t_a: int) -> float:
        """T for a state in which ``t_a`` real actions have been taken."""
        t = self.t0 * math.exp(self.dr * t_a)
        return t if t > self.t_min else self.t_min

    def probabilities(self, row: Sequence[float], t_a: int) -> list[float]:
        """The softmax distribution :meth:`select` samples from."""
        weights = self._weights(row, self.temperature(t_a))
        total = math.fsum(weights)
        return [w / total for w in weights]

    @staticmethod
    def _weights(row: Sequence[float], temperature: float) -> list[float]:
        m = max(row)
        inv = 1.0 / temperature
        exp = math.exp
        # (q - m) <= 0, so exp() is in [0, 1]; q - m may round to -inf for |Q| ~ 1e308: weight 0.
        return [exp((q - m) * inv) for q in row]

    def select(self, row: Sequence[float], t_a: int, uniform: Uniform) -> int:
        """Sample an action by inverse CDF with one uniform (inlined: ~1.2 µs for 8 actions)."""
        t = self.t0 * math.exp(self.dr * t_a)
        inv = 1.0 / (t if t > self.t_min else self.t_min)
        m = max(row)
        exp = math.exp
        # accumulate() by hand: ~15% faster than list(accumulate(listcomp)), same sums (0.0 + w
        # is w).
        total = 0.0
        cdf = []
        append = cdf.append
        for q in row:
            total += exp((q - m) * inv)
            append(total)
        i = bisect_right(cdf, uniform() * total)
        if i < len(cdf):
            return i
        # Only through rounding (u * total == total): the last action with weight > 0 takes it.
        return bisect_left(cdf, cdf[-1])

    def __repr__(self) -> str:
        return f"Boltzmann(t0={self.t0!r}, dr={self.dr!r}, t_min={self.t_min!r})"


class EpsilonGreedy:
    """With probability ε a uniformly random action (any of them), else a greedy one.

    Ties among greedy actions are broken uniformly at random: with all-zero initial Q values a
    lowest-index rule would walk a maze agent into the same wall for many steps.
    """

    __slots__ = ("epsilon",)

    def __init__(self, epsilon: float) -> None:
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon must be in [0, 1], got {epsilon}")
        self.epsilon = float(epsilon)

    def temperature(self, t_a: int) -> None:
        """ε-greedy has no temperature."""
        return None

    def probabilities(self, row: Sequence[float], t_a: int) -> list[float]:
        """The distribution :meth:`select` samples from."""
        n = len(row)
        m = max(row)
        ties = sum(1 for q in row if q == m)
        greedy_share = (1.0 - self.epsilon) / ties
        return [self.epsilon / n + (greedy_share if q == m else 0.0) for q in row]

    def select(self, row: Sequence[float], t_a: int, uniform: Uniform) -> int:
        """One uniform decides explore/exploit; a second picks the random action or the tie."""
        if uniform() < self.epsilon:
            return int(uniform() * len(row))
        m = max(row)
        if row.count(m) == 1:
            return row.index(m)
        ties = [i for i, q in enumerate(row) if q == m]
        return ties[int(uniform() * len(ties))]

    def __repr__(self) -> str:
        return f"EpsilonGreedy({self.epsilon!r})"
