"""The tabular learners compiled (numba): Q-learning, Q(λ) and Dyna-Q+ with D-17's uniform
planning, Boltzmann and ε-greedy selection, each the arithmetic of :mod:`minisim.learners` in
the same order, on the tables of :mod:`minisim.sim.kernel.layout` (learner ``j``'s rows).

What makes the floats the same: every product and sum is the Python one, unfused, in the
Python order (``(r + γ·max) - Q``, ``δ·e·α``, ``r + bonus + γ·max``); ``exp`` and ``sqrt`` are
the C library's, as in :mod:`math`; a learner's uniforms and normals come from its own
Generator in blocks of 1024, each drawn when a draw finds its block used up
(:class:`minisim.rng.RandomBlocks`). Q(λ)'s trace dict is a list of live keys in insertion
order with their values: what ``traces.items()`` visits, so a trace underflowed to 0.0 is
still visited (and adds a signed zero) exactly where the dict would visit it.
"""

from __future__ import annotations

import math

from numba import njit

from minisim.learners.q_lambda import SWEEP_EVERY
from minisim.model.spaces import N_ACTIONS, N_STATES
from minisim.sim.kernel.layout import (
    BLOCK,
    BOLTZMANN,
    DYNA_Q_PLUS,
    F_ALPHA,
    F_DECAY,
    F_DR,
    F_EPSILON,
    F_GAMMA,
    F_KAPPA,
    F_T0,
    F_TMIN,
    K_COUNT,
    K_LAST,
    K_LIVE,
    K_OUTS_N,
    K_PLAN,
    K_SAMPLES,
    K_TRACED,
    K_VISITS,
    L_COUNT_PLANNING,
    L_EXPLORE,
    L_INVERSE,
    L_KIND,
    L_LIVE_N,
    L_MIN_SAMPLES,
    L_MODEL_STEPS,
    L_PLAN_N,
    L_PLAN_STEPS,
    L_PLANNING,
    L_REAL,
    LEARNER_BLOCK,
    POS,
    Q_LEARNING,
    T_ALPHA,
    T_M2,
    T_MEAN,
    T_Q,
    T_ROWMAX,
    T_SAMPLES,
    T_STD,
    T_TRACE,
)
from minisim.sim.kernel.rules import take

N_A = N_ACTIONS


@njit(cache=True, error_model="numpy")
def _refill(s, blocks, gen, b):
    """Learner block ``b`` drawn anew from the learner's Generator ``gen`` (rules.refill's
    learner half: the hot path holds one Generator, not the run's tuple of them, whose
    reference counts would cost more than the draws)."""
    if (b - LEARNER_BLOCK) & 1:
        blocks[b, :] = gen.standard_normal(BLOCK)
    else:
        blocks[b, :] = gen.random(BLOCK)
    s[POS + b] = 0


@njit(cache=True, error_model="numpy", inline="always")
def _uniform(s, blocks, gen, j):
    b = LEARNER_BLOCK + 2 * j
    if s[POS + b] == BLOCK:
        _refill(s, blocks, gen, b)
    return take(s, blocks, b)


@njit(cache=True, error_model="numpy", inline="always")
def _normal(s, blocks, gen, j):
    b = LEARNER_BLOCK + 2 * j + 1
    if s[POS + b] == BLOCK:
        _refill(s, blocks, gen, b)
    return take(s, blocks, b)


@njit(cache=True, error_model="numpy")
def rescan(lt, j, state):
    """TabularLearner._rescan: the row's max again."""
    o = state * N_A
    m = lt[j, T_Q, o]
    for i in range(1, N_A):
        x = lt[j, T_Q, o + i]
        if x > m:
            m = x
    lt[j, T_ROWMAX, state] = m


@njit(cache=True, error_model="numpy", inline="always")
def _set_q(lt, j, st, k, old, new):
    """Q(s, a) from ``old`` to ``new``, the row's max kept exact as every Python writer keeps
    it: ``new >= max`` is the max; ``old == max`` (and new below it) rescans; else unchanged."""
    lt[j, T_Q, k] = new
    m = lt[j, T_ROWMAX, st]
    if new >= m:
        lt[j, T_ROWMAX, st] = new
    elif old == m:
        rescan(lt, j, st)


@njit(cache=True, error_model="numpy", inline="always")
def select(s, blocks, gen, li, lf, lt, lk, cdf, j, state):
    """TabularLearner.select: Boltzmann.select or EpsilonGreedy.select on the row of
    ``state`` (``cdf``: eight floats of scratch)."""
    o = state * N_A
    m = lt[j, T_Q, o]
    for i in range(1, N_A):
        if lt[j, T_Q, o + i] > m:
            m = lt[j, T_Q, o + i]
    if li[j, L_EXPLORE] == BOLTZMANN:
        t = lf[j, F_T0] * math.exp(lf[j, F_DR] * lk[j, K_VISITS, state])
        t_min = lf[j, F_TMIN]
        inv = 1.0 / (t if t > t_min else t_min)
        total = 0.0
        for i in range(N_A):
            total += math.exp((lt[j, T_Q, o + i] - m) * inv)
            cdf[i] = total
        x = _uniform(s, blocks, gen, j) * total
        for i in range(N_A):  # bisect_right
            if cdf[i] > x:
                return i
        for i in range(N_A):  # only through rounding: bisect_left(cdf, cdf[-1])
            if cdf[i] >= cdf[N_A - 1]:
                return i
        return 0  # a NaN total (a NaN or infinite Q): bisect_left finds nothing less, 0
    if _uniform(s, blocks, gen, j) < lf[j, F_EPSILON]:
        return int(_uniform(s, blocks, gen, j) * N_A)
    if m != m:  # max() kept a NaN first entry; row.count finds it by identity: index 0
        return 0
    ties = 0
    first = -1
    for i in range(N_A):
        if lt[j, T_Q, o + i] == m:
            ties += 1
            if first < 0:
                first = i
    if ties == 1:
        return first
    pick = int(_uniform(s, blocks, gen, j) * ties)
    for i in range(N_A):
        if lt[j, T_Q, o + i] == m:
            if pick == 0:
                return i
            pick -= 1
    return first


@njit(cache=True, error_model="numpy", inline="always")
def _count(li, lf, lt, lk, j, k):
    """A count of the pair (D-10): n += 1 and α = step_size(n), cached; returns α."""
    n = lk[j, K_COUNT, k] + 1
    lk[j, K_COUNT, k] = n
    alpha = 1.0 / n if li[j, L_INVERSE] else lf[j, F_ALPHA]
    lt[j, T_ALPHA, k] = alpha
    return alpha


@njit(cache=True, error_model="numpy", inline="always")
def q_learning(li, lf, lt, lk, j, st, a, r, s2):
    """QLearning.update (never terminal: the robot's task continues)."""
    k = st * N_A + a
    alpha = _count(li, lf, lt, lk, j, k)
    lk[j, K_VISITS, st] += 1
    li[j, L_REAL] += 1
    before = lt[j, T_Q, k]
    delta = (r + lf[j, F_GAMMA] * lt[j, T_ROWMAX, s2]) - before
    _set_q(lt, j, st, k, before, before + alpha * delta)


@njit(cache=True, error_model="numpy", inline="always")
def q_lambda(li, lf, lt, lk, fallen, j, st, a, r, s2):
    """QLambda._learn: the Watkins cut deferred to here, the accumulating trace, one δ for
    every traced pair (``fallen``: sixteen flags of scratch)."""
    k = st * N_A + a
    live = li[j, L_LIVE_N]
    if live and lt[j, T_Q, k] < lt[j, T_ROWMAX, st]:  # traces.clear()
        for i in range(live):
            lk[j, K_TRACED, lk[j, K_LIVE, i]] = 0
        live = 0
    _count(li, lf, lt, lk, j, k)  # α(s, a) into the table the traced pairs read
    lk[j, K_VISITS, st] += 1
    li[j, L_REAL] += 1
    before = lt[j, T_Q, k]
    delta = (r + lf[j, F_GAMMA] * lt[j, T_ROWMAX, s2]) - before
    if lk[j, K_TRACED, k]:  # traces[k] = traces.get(k, 0.0) + 1.0
        lt[j, T_TRACE, k] = lt[j, T_TRACE, k] + 1.0
    else:
        lk[j, K_TRACED, k] = 1
        lk[j, K_LIVE, live] = k
        live += 1
        lt[j, T_TRACE, k] = 0.0 + 1.0
    decay = lf[j, F_DECAY]
    if delta >= 0.0:
        for i in range(live):
            x = lk[j, K_LIVE, i]
            e = lt[j, T_TRACE, x]
            new = lt[j, T_Q, x] + delta * e * lt[j, T_ALPHA, x]
            lt[j, T_Q, x] = new
            lt[j, T_TRACE, x] = e * decay
            sx = x // N_A
            if new > lt[j, T_ROWMAX, sx]:
                lt[j, T_ROWMAX, sx] = new
    else:
        any_fallen = False
        for i in range(live):
            x = lk[j, K_LIVE, i]
            e = lt[j, T_TRACE, x]
            old = lt[j, T_Q, x]
            lt[j, T_Q, x] = old + delta * e * lt[j, T_ALPHA, x]
            lt[j, T_TRACE, x] = e * decay
            sx = x // N_A
            if old == lt[j, T_ROWMAX, sx]:
                fallen[sx] = 1
                any_fallen = True
        if any_fallen:
            for sx in range(N_STATES):
                if fallen[sx]:
                    fallen[sx] = 0
                    rescan(lt, j, sx)
    if decay == 0.0:
        for i in range(live):
            lk[j, K_TRACED, lk[j, K_LIVE, i]] = 0
        live = 0
    elif li[j, L_REAL] % SWEEP_EVERY == 0:  # the zeros swept out, the order kept
        kept = 0
        for i in range(live):
            x = lk[j, K_LIVE, i]
            if lt[j, T_TRACE, x] != 0.0:
                lk[j, K_LIVE, kept] = x
                kept += 1
            else:
                lk[j, K_TRACED, x] = 0
        live = kept
    li[j, L_LIVE_N] = live


@njit(cache=True, error_model="numpy", inline="always")
def model_add(li, lt, lk, lo, lc, j, st, a, r, s2):
    """Model.add (``plan_untried`` off): Welford's mean and variance, the next states' counts
    kept cumulative, the pair plannable at ``min_samples``."""
    steps = li[j, L_MODEL_STEPS] + 1
    li[j, L_MODEL_STEPS] = steps
    k = st * N_A + a
    c = lk[j, K_SAMPLES, k] + 1
    lk[j, K_SAMPLES, k] = c
    if c == li[j, L_MIN_SAMPLES]:
        lk[j, K_PLAN, li[j, L_PLAN_N]] = k
        li[j, L_PLAN_N] += 1
    lk[j, K_LAST, k] = steps
    mean = lt[j, T_MEAN, k]
    d = r - mean
    mean += d / c
    lt[j, T_MEAN, k] = mean
    m2 = lt[j, T_M2, k] + d * (r - mean)
    lt[j, T_M2, k] = m2
    lt[j, T_STD, k] = math.sqrt(m2 / c)
    n = lk[j, K_OUTS_N, k]
    i = 0
    while i < n and lo[j, k, i] != s2:
        i += 1
    if i < n:
        for x in range(i, n):
            lc[j, k, x] += 1.0
    else:
        lo[j, k, n] = s2
        lc[j, k, n] = float(c)
        n += 1
        lk[j, K_OUTS_N, k] = n
    lt[j, T_SAMPLES, k] = lc[j, k, n - 1]


@njit(cache=True, error_model="numpy", inline="always")
def plan(s, blocks, gen, li, lf, lt, lk, lo, lc, j):
    """DynaQPlus._plan (D-17 ``uniform``): each backup a plannable pair drawn uniformly, a
    model reward and next state, the D-11 bonus κ√τ, a one-step backup (D-12)."""
    n_plan = li[j, L_PLAN_N]
    steps = li[j, L_PLAN_STEPS]
    if n_plan == 0 or steps == 0:
        return
    n_plannable = float(n_plan)
    now = li[j, L_MODEL_STEPS]
    gamma, kappa = lf[j, F_GAMMA], lf[j, F_KAPPA]
    counting = li[j, L_COUNT_PLANNING]
    for _ in range(steps):
        k = lk[j, K_PLAN, int(math.floor(_uniform(s, blocks, gen, j) * n_plannable))]
        st = k // N_A
        mean, sd = lt[j, T_MEAN, k], lt[j, T_STD, k]
        r = mean + sd * _normal(s, blocks, gen, j) if sd else mean
        n = lk[j, K_OUTS_N, k]
        if n == 1:
            s2 = lo[j, k, 0]
        else:
            x = _uniform(s, blocks, gen, j) * lt[j, T_SAMPLES, k]
            i = 0
            while lc[j, k, i] <= x:  # bisect_right
                i += 1
            s2 = lo[j, k, i]
        bonus = kappa * math.sqrt(now - lk[j, K_LAST, k])
        # s2 < 0: TERMINAL
        target = r + bonus if s2 < 0 else r + bonus + gamma * lt[j, T_ROWMAX, s2]
        alpha = _count(li, lf, lt, lk, j, k) if counting else lt[j, T_ALPHA, k]
        old = lt[j, T_Q, k]
        _set_q(lt, j, st, k, old, old + alpha * (target - old))
    li[j, L_PLANNING] += steps


@njit(cache=True, error_model="numpy", inline="always")
def update(s, blocks, gen, li, lf, lt, lk, lo, lc, fallen, j, st, a, r, s2):
    """Learner ``j``'s update from one real step; Q(s, a) after it (and any planning)."""
    kind = li[j, L_KIND]
    if kind == Q_LEARNING:
        q_learning(li, lf, lt, lk, j, st, a, r, s2)
    else:
        q_lambda(li, lf, lt, lk, fallen, j, st, a, r, s2)
        if kind == DYNA_Q_PLUS:
            model_add(li, lt, lk, lo, lc, j, st, a, r, s2)
            plan(s, blocks, gen, li, lf, lt, lk, lo, lc, j)
    return lt[j, T_Q, st * N_A + a]
