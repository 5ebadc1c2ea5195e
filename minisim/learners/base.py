"""What every tabular learner shares: the Q table, the counts, action selection, the API.

Integers in, integers out: states and actions are indices, nothing here knows about robots.

The tables are flat Python lists indexed by ``k = s * n_actions + a``, not numpy arrays: the hot
path reads and writes single entries and 8-entry rows, where list access costs ~30 ns against
~100-1000 ns per numpy call. :attr:`TabularLearner.q` hands out a numpy *copy* for everyone else.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import NamedTuple

import numpy as np

from ..rng import RandomBlocks
from .exploration import Exploration
from .step_size import InverseCount, StepSize


class Update(NamedTuple):
    """What one real step did to Q(s,a) of the pair actually taken.

    ``q_after`` is Q(s,a) when :meth:`TabularLearner.update` returns, i.e. after the real update
    *and* any planning that followed it (Dyna-Q+). ``alpha`` and ``td_error`` are those of the
    real update; ``planning_updates`` is the number of planning backups this call made.
    """

    q_before: float
    q_after: float
    alpha: float
    td_error: float
    planning_updates: int


# NamedTuple's generated __new__ processes keywords (~270 ns); tuple.__new__ takes ~150 ns.
_tuple_new = tuple.__new__


class TabularLearner(ABC):
    """Q table, n(s,a), t_A(s) and action selection; subclasses define :meth:`update`.

    Counters (D-10): ``n(s,a)`` counts real executions of the pair plus, in Dyna-Q+ with
    ``count_planning=True``, its planning backups; α(s,a) is ``step_size(n(s,a))``, cached per pair.
    ``t_A(s)`` (:meth:`visits`) counts real actions taken in s, i.e. calls to ``update(s, ...)``;
    it drives the Boltzmann temperature. ``q_init`` is the initial Q value (D-15: 0).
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
    ) -> None:
        if n_states < 1 or n_actions < 1:
            raise ValueError(f"need >= 1 state and action, got {n_states}x{n_actions}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        if not isinstance(rng, np.random.Generator):
            raise TypeError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        self.n_states = n_states
        self.n_actions = n_actions
        self.gamma = float(gamma)
        self.step_size = step_size
        # The bound __call__, for the hot paths: calling the instance itself goes through the
        # type's call slot and a method lookup on every call (~3x the cost).
        self._step_size = step_size.__call__
        # α = 1/n (the paper's step size) is written out where α is computed: a division
        # instead of a Python call, and the same division InverseCount makes, so the same bits.
        self._inverse_count = type(step_size) is InverseCount
        self.exploration = exploration
        self.q_init = float(q_init)
        self._random = RandomBlocks(rng)
        size = n_states * n_actions
        self._q: list[float] = [self.q_init] * size
        self._n: list[int] = [0] * size
        # α(s,a) for the current n(s,a); the value for n = 0 is never used by an update.
        self._alpha: list[float] = [0.0] * size
        self._visits: list[int] = [0] * n_states
        # max_a Q(s, a) per state, kept exact by every writer of Q: max() over an 8-entry row
        # costs ~200 ns and the planner needs one per backup. See _rescan().
        self._rowmax: list[float] = [self.q_init] * n_states
        self._state_of: list[int] = [k // n_actions for k in range(size)]
        self.real_updates = 0
        self.planning_updates = 0

    # -- learning ---------------------------------------------------------------------------

    @abstractmethod
    def update(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> Update:
        """Learn from the real transition (s, a, r, s2).

        ``terminal=True`` means s2 is terminal: no bootstrap (target = r) and the episode ends
        (traces are cleared). The robot never terminates; the maze tests do.
        """

    def end_episode(self) -> None:
        """Forget anything tied to the current trajectory (traces). Q and counts stay."""
        return None  # one-step learners keep nothing per episode

    def _rescan(self, s: int) -> None:
        """Recompute ``_rowmax[s]``. Every writer of Q(s, a), going from old to new, inlines:
        ``new >= max`` -> new is the max; ``old == max`` (and new < old) -> rescan; else unchanged.
        """
        o = s * self.n_actions
        self._rowmax[s] = max(self._q[o : o + self.n_actions])

    # -- acting -----------------------------------------------------------------------------

    def select(self, state: int) -> int:
        """Exploratory action in ``state``, drawn with the learner's own rng."""
        o = state * self.n_actions
        return self.exploration.select(
            self._q[o : o + self.n_actions], self._visits[state], self._random.uniform
        )

    def greedy(self, state: int) -> int:
        """argmax_a Q(state, a); ties go to the lowest index."""
        o = state * self.n_actions
        row = self._q[o : o + self.n_actions]
        return row.index(max(row))

    def greedy_policy(self) -> list[int]:
        """:meth:`greedy` for every state."""
        return [self.greedy(s) for s in range(self.n_states)]

    def temperature(self, state: int) -> float | None:
        """Boltzmann temperature T(state) now; None for exploration without a temperature."""
        return self.exploration.temperature(self._visits[state])

    # -- reading ----------------------------------------------------------------------------

    @property
    def q(self) -> np.ndarray:
        """The Q table, shape (n_states, n_actions), float64: a fresh copy (changing it is moot)."""
        return np.array(self._q, dtype=np.float64).reshape(self.n_states, self.n_actions)

    def q_rows(self) -> tuple[tuple[float, ...], ...]:
        """The Q table as a tuple of rows: what a snapshot record holds (sliced from the flat
        table, a third of the cost of going through :attr:`q`)."""
        q, n = self._q, self.n_actions
        return tuple([tuple(q[o : o + n]) for o in range(0, len(q), n)])

    @property
    def counts(self) -> np.ndarray:
        """n(s,a) (D-10) as a fresh (n_states, n_actions) int64 array."""
        return np.array(self._n, dtype=np.int64).reshape(self.n_states, self.n_actions)

    def value(self, state: int, action: int) -> float:
        """Q(state, action), without copying the table."""
        return self._q[state * self.n_actions + action]

    def max_value(self, state: int) -> float:
        """max_a Q(state, a) (from a cache that every update keeps exact)."""
        return self._rowmax[state]

    def count(self, state: int, action: int) -> int:
        """n(state, action) (D-10)."""
        return self._n[state * self.n_actions + action]

    def alpha(self, state: int, action: int) -> float:
        """α(state, action) that the pair's next trace update would use (0.0 before any count)."""
        return self._alpha[state * self.n_actions + action]

    def visits(self, state: int) -> int:
        """t_A(state): real actions taken in ``state``."""
        return self._visits[state]

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}({self.n_states}x{self.n_actions}, gamma={self.gamma}, "
            f"step_size={self.step_size!r}, exploration={self.exploration!r})"
        )
