"""The Dyna-Q+ model: per pair, what real experience says the environment does (paper §III-E).

Per (s,a): the number of real samples, the running mean and population variance of the rewards
(Welford: the model never stores the rewards themselves, so its size is fixed), the counts of
each next state seen, kept cumulative for sampling by bisection (a terminal next state is its own
outcome, :data:`TERMINAL`), and the real step at which the pair was last taken (the clock of the
D-11 exploration bonus).

Layout: flat lists indexed by ``k = s * n_actions + a``. The planner in :mod:`.dyna_q_plus`
reads them directly (the public attributes below); everyone else should use the methods.
"""

from __future__ import annotations

import math

#: Outcome recorded for a transition into a terminal state.
TERMINAL = -1


class Model:
    """Sample statistics per pair, and which pairs planning may pick.

    A pair becomes eligible once it has ``min_samples`` real samples (paper: 5) and stays so.
    :attr:`plannable` lists the keys planning picks from, uniformly: the eligible pairs in the
    order they became eligible, plus, with ``plan_untried=True``, the untried pairs below.

    ``plan_untried`` is Sutton & Barto's footnote to Dyna-Q+ (2nd ed. §8.3): once a state has
    been acted in for real, each of its actions never tried there is planned as if it led back
    to the same state with reward 0 (its τ counting from that first visit). Without it the D-11
    bonus only inflates pairs already tried, so a greedy agent prefers them to untried ones and
    explores *less* than Dyna-Q. Off by default: the paper plans only pairs with enough samples.
    """

    def __init__(
        self, n_states: int, n_actions: int, *, min_samples: int = 5, plan_untried: bool = False
    ) -> None:
        if min_samples < 1:
            raise ValueError(f"min_samples must be >= 1, got {min_samples}")
        self.n_states = n_states
        self.n_actions = n_actions
        self.min_samples = min_samples
        self.plan_untried = plan_untried
        size = n_states * n_actions
        self.samples: list[int] = [0] * size
        self.reward_mean: list[float] = [0.0] * size
        self.reward_std: list[float] = [0.0] * size
        self._m2: list[float] = [0.0] * size
        #: Per pair, the next states seen (TERMINAL included), in order of first appearance.
        self.outcomes: list[list[int]] = [[] for _ in range(size)]
        #: Per pair, cumulative counts over :attr:`outcomes` (the last entry is the sample count),
        #: held as floats: the planner bisects them with a float, and float-to-int comparisons
        #: take a slow path (the counts stay exact integers far beyond any run's length).
        self.outcome_cdf: list[list[float]] = [[] for _ in range(size)]
        self.last_taken: list[int] = [0] * size
        self.plannable: list[int] = []
        self._acted_in: list[bool] = [False] * n_states
        #: Real samples added so far (the clock of τ, D-11).
        self.steps = 0

    def add(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> None:
        """Record one real transition."""
        self.steps += 1
        o = s * self.n_actions
        k = o + a
        if self.plan_untried and not self._acted_in[s]:
            self._acted_in[s] = True
            for j in range(o, o + self.n_actions):
                self.last_taken[j] = self.steps
                self.plannable.append(j)
        c = self.samples[k] + 1
        self.samples[k] = c
        if c == 1 and self.plan_untried:
            if self.min_samples > 1:
                self.plannable.remove(k)  # tried: planned again once it has min_samples samples
        elif c == self.min_samples:
            self.plannable.append(k)
        self.last_taken[k] = self.steps
        mean = self.reward_mean[k]
        d = r - mean
        mean += d / c
        self.reward_mean[k] = mean
        m2 = self._m2[k] + d * (r - mean)
        self._m2[k] = m2
        self.reward_std[k] = math.sqrt(m2 / c)  # population std: 0 for a single sample
        outcome = TERMINAL if terminal else s2
        outs = self.outcomes[k]
        cdf = self.outcome_cdf[k]
        if outcome in outs:
            for i in range(outs.index(outcome), len(cdf)):
                cdf[i] += 1.0
        else:
            outs.append(outcome)
            cdf.append(float(c))

    # -- reading ----------------------------------------------------------------------------

    def count(self, s: int, a: int) -> int:
        """Real samples of (s, a)."""
        return self.samples[s * self.n_actions + a]

    def reward_stats(self, s: int, a: int) -> tuple[float, float]:
        """(mean, population std) of the real rewards of (s, a)."""
        k = s * self.n_actions + a
        return self.reward_mean[k], self.reward_std[k]

    def next_state_counts(self, s: int, a: int) -> dict[int, int]:
        """{next state (or TERMINAL): count} for (s, a)."""
        k = s * self.n_actions + a
        cdf = self.outcome_cdf[k]
        return {o: int(cdf[i] - (cdf[i - 1] if i else 0)) for i, o in enumerate(self.outcomes[k])}

    def tau(self, s: int, a: int) -> int:
        """Real steps since (s, a) was last taken (D-11); meaningless for a pair never taken."""
        return self.steps - self.last_taken[s * self.n_actions + a]

    def is_eligible(self, s: int, a: int) -> bool:
        """Whether (s, a) has enough real samples to be planned from its statistics."""
        return self.samples[s * self.n_actions + a] >= self.min_samples

    def eligible_pairs(self) -> list[tuple[int, int]]:
        """Eligible (s, a) pairs, in the order they became eligible."""
        n = self.min_samples
        return [divmod(k, self.n_actions) for k in self.plannable if self.samples[k] >= n]

    def plannable_pairs(self) -> list[tuple[int, int]]:
        """The pairs planning picks from: eligible ones, plus untried ones if ``plan_untried``."""
        return [divmod(k, self.n_actions) for k in self.plannable]
