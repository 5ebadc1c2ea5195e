"""The Dyna-Q+ model: per pair, what real experience says the environment does (paper §III-E).

Per (s,a): the number of real samples, the running mean and population variance of the rewards
(Welford: the model never stores the rewards themselves, so its size is fixed), the counts of
each next state seen, kept cumulative for sampling by bisection (a terminal next state is its own
outcome, :data:`TERMINAL`), and the real step at which the pair was last taken (the clock of the
D-11 exploration bonus).

Layout: per pair ``k = s * n_actions + a``, one :data:`Record` (a list, updated in place) with
what a planning backup reads, plus flat lists of the rest. The planner in :mod:`.dyna_q_plus`
reads :attr:`Model.plan` directly; everyone else should use the methods.
"""

from __future__ import annotations

from math import sqrt

#: Outcome recorded for a transition into a terminal state.
TERMINAL = -1

#: What a planning backup reads of one pair, in one list so that a backup makes one list read
#: and an unpack instead of eight list reads: ``[k, s, reward mean, reward std, next, cdf,
#: samples, last taken]``. ``cdf`` is the pair's cumulative next-state counts (floats: the
#: planner bisects them with a float, and float-to-int comparisons take a slow path; the counts
#: stay exact integers far beyond any run's length), ``samples`` its last entry, and ``next``
#: the list of next states it counts. While at most one next state has been seen, ``next`` is
#: that state (or s itself for an untried pair, planned as a self-loop with reward 0) and
#: ``cdf`` None, so the planner draws no uniform for it.
Record = list
_MEAN, _STD, _NEXT, _CDF, _SAMPLES, _LAST = range(2, 8)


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
        self._m2: list[float] = [0.0] * size
        #: Per pair, the next states seen (TERMINAL included), in order of first appearance.
        self.outcomes: list[list[int]] = [[] for _ in range(size)]
        #: Per pair, cumulative counts over :attr:`outcomes` (see :data:`Record`).
        self.outcome_cdf: list[list[float]] = [[] for _ in range(size)]
        #: Per pair, its :data:`Record`.
        self.records: list[Record] = [
            [k, k // n_actions, 0.0, 0.0, k // n_actions, None, 0.0, 0] for k in range(size)
        ]
        self.plannable: list[int] = []
        #: The records of :attr:`plannable`, in the same order (the same list objects).
        self.plan: list[Record] = []
        #: Bumped whenever :attr:`plan` changes (rarely: a pair becoming plannable), so a reader
        #: can cache what it derives from the plan.
        self.plan_version = 0
        self._acted_in: list[bool] = [False] * n_states
        #: Real samples added so far (the clock of τ, D-11).
        self.steps = 0

    def add(self, s: int, a: int, r: float, s2: int, terminal: bool = False) -> None:
        """Record one real transition."""
        steps = self.steps = self.steps + 1
        o = s * self.n_actions
        k = o + a
        if self.plan_untried and not self._acted_in[s]:
            self._acted_in[s] = True
            for j in range(o, o + self.n_actions):
                self.records[j][_LAST] = steps
                self._make_plannable(j)
        samples = self.samples
        c = samples[k] = samples[k] + 1
        if c == 1 and self.plan_untried:
            if self.min_samples > 1:
                i = self.plannable.index(k)  # tried: planned again once it has min_samples
                del self.plannable[i], self.plan[i]
                self.plan_version += 1
        elif c == self.min_samples:
            self._make_plannable(k)
        record = self.records[k]
        record[_LAST] = steps
        mean = record[_MEAN]
        d = r - mean
        mean += d / c
        record[_MEAN] = mean
        m2s = self._m2
        m2 = m2s[k] = m2s[k] + d * (r - mean)
        record[_STD] = sqrt(m2 / c)  # population std: 0 for a single sample
        outcome = TERMINAL if terminal else s2
        outs = self.outcomes[k]
        cdf = self.outcome_cdf[k]
        if outcome in outs:
            for i in range(outs.index(outcome), len(cdf)):
                cdf[i] += 1.0
        else:
            outs.append(outcome)
            cdf.append(float(c))
            if len(outs) == 1:
                record[_NEXT] = outcome
            else:
                record[_NEXT], record[_CDF] = outs, cdf
        record[_SAMPLES] = cdf[-1]

    def _make_plannable(self, k: int) -> None:
        self.plan_version += 1
        self.plannable.append(k)
        self.plan.append(self.records[k])

    # -- reading ----------------------------------------------------------------------------

    def count(self, s: int, a: int) -> int:
        """Real samples of (s, a)."""
        return self.samples[s * self.n_actions + a]

    def reward_stats(self, s: int, a: int) -> tuple[float, float]:
        """(mean, population std) of the real rewards of (s, a)."""
        record = self.records[s * self.n_actions + a]
        return record[_MEAN], record[_STD]

    def next_state_counts(self, s: int, a: int) -> dict[int, int]:
        """{next state (or TERMINAL): count} for (s, a)."""
        k = s * self.n_actions + a
        cdf = self.outcome_cdf[k]
        return {o: int(cdf[i] - (cdf[i - 1] if i else 0)) for i, o in enumerate(self.outcomes[k])}

    def tau(self, s: int, a: int) -> int:
        """Real steps since (s, a) was last taken (D-11); meaningless for a pair never taken."""
        return self.steps - self.records[s * self.n_actions + a][_LAST]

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
