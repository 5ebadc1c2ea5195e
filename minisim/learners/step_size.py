"""Step sizes α as a function of the pair's count n(s,a).

The learner calls the step size only when n(s,a) changes and caches α(s,a) in a table, so that
Q(λ) can move every traced pair with its own α (D-10) without calling anything per pair.
"""

from __future__ import annotations

from typing import Protocol


class StepSize(Protocol):
    """α for a pair that has been counted ``n`` >= 1 times."""

    def __call__(self, n: int) -> float: ...


class InverseCount:
    """α = 1/n(s,a), n counted *after* the increment: the first update has α = 1 (paper §IV-D).

    Which events raise n is the learner's business: real executions, and planning backups in
    Dyna-Q+ by default (D-10).
    """

    __slots__ = ()

    def __call__(self, n: int) -> float:
        return 1.0 / n

    def __repr__(self) -> str:
        return "InverseCount()"


class PowerCount:
    """α = n(s,a)^-ω, ω in (1/2, 1]; ω = 1 is :class:`InverseCount`.

    Not the paper's schedule: it exists because α = 1/n makes Q-learning converge only at rate
    ~n^-(1-γ) (Even-Dar & Mansour 2003, "Learning rates for Q-learning"), too slow to check
    against Q* in a test, while ω in (1/2, 1) converges polynomially.
    """

    __slots__ = ("omega",)

    def __init__(self, omega: float) -> None:
        if not 0.5 < omega <= 1.0:
            raise ValueError(f"omega must be in (0.5, 1], got {omega}")
        self.omega = float(omega)

    def __call__(self, n: int) -> float:
        return n**-self.omega

    def __repr__(self) -> str:
        return f"PowerCount({self.omega!r})"


class Constant:
    """α fixed (the textbook mazes use α = 0.1 or 1.0)."""

    __slots__ = ("alpha",)

    def __init__(self, alpha: float) -> None:
        if not 0.0 < alpha <= 1.0:
            raise ValueError(f"alpha must be in (0, 1], got {alpha}")
        self.alpha = float(alpha)

    def __call__(self, n: int) -> float:
        return self.alpha

    def __repr__(self) -> str:
        return f"Constant({self.alpha!r})"
