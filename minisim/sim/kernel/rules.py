"""The compiled loop's small functions: its event queue, random blocks and sums, and the
model's rules it applies (the drive clock, Eq. 7 and D-3, D-6's needs, D-5's durations, Eq. 9),
each the arithmetic of the SimPy path's function it names, in the same order.

Every function is compiled with ``error_model="numpy"``: no check for a division by zero before
each division, which took a quarter of the loop's time. None can divide by zero (the tick is at
least 1 ms, a duration too, the stimulus scale is positive, the other divisors are constants),
and the check only raised: the results are the same.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from minisim.sim.kernel.layout import (
    B_END,
    B_INDEX,
    B_START,
    BEFORE,
    BLOCK,
    BLOCK_GEN,
    BOOST_MUSIC,
    BOOST_USER,
    BURST_MEAN,
    CHOICES,
    DEFICIT,
    DIVISOR,
    DOM,
    DUR_A,
    DUR_B,
    DUR_KIND,
    DUR_SCALE,
    END_MS,
    EXP_RANGE,
    EXPONENTIAL,
    F_SMP,
    FIXED,
    FULL,
    GAP_MEAN,
    HEAP_N,
    HI,
    HYSTERESIS,
    IDEAL,
    INFINITE,
    LEARNERS,
    LO,
    LOGNORMAL,
    LONGEST,
    MUSIC_ON,
    N_SAMPLES,
    N_SMP,
    N_TAIL,
    NEED_MUSIC,
    NEED_TRUTH,
    NEED_USER,
    NEUMAIER,
    NEVER,
    NEXT_SAMPLE,
    NEXT_TAIL,
    NO_BURSTS,
    NORMALS,
    NOW,
    OVERFLOW,
    PERC,
    POS,
    PRESENT,
    RANDOM_BURSTS,
    SAMPLE_C,
    SAMPLE_MS,
    SAMPLE_SUM,
    SCALED,
    SEQ,
    SEQ_MODE,
    SEQ_OFFSET,
    SMP_CAP,
    TABLE_BURSTS,
    TAIL_AT,
    TAIL_CAP,
    TAIL_EVERY,
    THRESHOLD,
    TICK,
    TICK_MS,
    UNIFORM,
    UNIFORMS,
    WARMUP_MS,
    R,
    V,
)

# ------------------------------------------------------------------ the event queue


@njit(cache=True, error_model="numpy")
def _less(heap, i, j):
    if heap[i, 0] != heap[j, 0]:
        return heap[i, 0] < heap[j, 0]
    if heap[i, 1] != heap[j, 1]:
        return heap[i, 1] < heap[j, 1]
    return heap[i, 2] < heap[j, 2]


@njit(cache=True, error_model="numpy")
def _swap(heap, i, j):
    for c in range(7):
        x = heap[i, c]
        heap[i, c] = heap[j, c]
        heap[j, c] = x


@njit(cache=True, error_model="numpy")
def push(s, heap, time, priority, kind, a, b, c):
    """Queue an event, as SimPy queues one: with the next event id."""
    n = s[HEAP_N]
    if n == heap.shape[0]:
        s[OVERFLOW] = FULL
        return
    heap[n, 0] = time
    heap[n, 1] = priority
    heap[n, 2] = s[SEQ]
    heap[n, 3] = kind
    heap[n, 4] = a
    heap[n, 5] = b
    heap[n, 6] = c
    s[SEQ] += 1
    s[HEAP_N] = n + 1
    i = n
    while i > 0:
        parent = (i - 1) >> 1
        if _less(heap, i, parent):
            _swap(heap, i, parent)
            i = parent
        else:
            break


@njit(cache=True, error_model="numpy")
def pop(s, heap, out):
    """Take the first event into ``out`` (``heappop``)."""
    for c in range(7):
        out[c] = heap[0, c]
    n = s[HEAP_N] - 1
    s[HEAP_N] = n
    if n == 0:
        return
    for c in range(7):
        heap[0, c] = heap[n, c]
    i = 0
    while True:
        left = 2 * i + 1
        if left >= n:
            break
        child = left
        if left + 1 < n and _less(heap, left + 1, left):
            child = left + 1
        if _less(heap, child, i):
            _swap(heap, i, child)
            i = child
        else:
            break


# ------------------------------------------------------------------ random blocks


@njit(cache=True, error_model="numpy")
def refill(s, blocks, gens, b):
    """Block ``b`` drawn anew from its Generator, when a draw finds it used up (rare: a call
    of its own, the one that takes the Generators: passing them costs a reference count each,
    so nothing on the hot path takes them). The learners' blocks are drawn by
    ``learners._refill``, from their own Generator alone."""
    gen = gens[BLOCK_GEN[b]]
    if b == NORMALS:
        blocks[b, :] = gen.standard_normal(BLOCK)
    elif b in (UNIFORMS, CHOICES):
        blocks[b, :] = gen.random(BLOCK)
    else:
        blocks[b, :] = gen.standard_exponential(BLOCK)
    s[POS + b] = 0


@njit(cache=True, error_model="numpy", inline="always")
def take(s, blocks, b):
    """The next variate of block ``b``, which holds one (RandomBlocks.uniform/normal/...)."""
    i = s[POS + b]
    s[POS + b] = i + 1
    return blocks[b, i]


# ------------------------------------------------------------------ sums as the builtin's


@njit(cache=True, error_model="numpy")
def add(total, c, x, neumaier):
    """One addition of ``sum()`` (RunningSum.add): plain, or Neumaier's (Python >= 3.12)."""
    t = total + x
    if neumaier:
        if abs(total) >= abs(x):
            c += (total - t) + x
        else:
            c += (x - t) + total
    return t, c


@njit(cache=True, error_model="numpy")
def total_of(total, c):
    """RunningSum.value: the compensation added if finite and non-zero."""
    if c != 0.0 and c - c == 0.0:
        return total + c
    return total


# ------------------------------------------------------------------ the drive clock


@njit(cache=True, error_model="numpy", inline="always")
def wellbeing_at(s, q, ts, tick_ms, neumaier):
    """Eq. 10 at instant ``ts``, from the clock as it was last synced (closed form)."""
    k = ts // tick_ms - s[TICK]
    total, c = 0.0, 0.0
    for i in range(4):
        x = s[V + i] + k * s[R + i]
        if x <= s[LO + i]:
            x = s[LO + i]
        elif x >= s[HI + i]:
            x = s[HI + i]
        total, c = add(total, c, abs(x / FIXED - q[IDEAL + i]), neumaier)
    return 100.0 - total_of(total, c) / 4


@njit(cache=True, error_model="numpy")
def samples_upto(s, f, p, q, t):
    """LazySamples.due(t): the wellbeing samples at instants up to ``t``, from the clock as it
    was last synced (closed form), into the value's sum when in [warm-up, end); and an extra
    sampler's (Simulation.add_sampler), into its record."""
    ts = s[NEXT_SAMPLE]
    tick_ms, end, warm, every, neumaier = (
        p[TICK_MS],
        p[END_MS],
        p[WARMUP_MS],
        p[SAMPLE_MS],
        p[NEUMAIER],
    )
    while ts <= t and ts < end:
        w = wellbeing_at(s, q, ts, tick_ms, neumaier)
        if p[LEARNERS]:  # into the record, for the tally (its times: every sample_ms from 0)
            if s[N_SMP] == p[SMP_CAP]:  # cannot happen within one advance: never write past
                s[OVERFLOW] = FULL
                return
            f[F_SMP + s[N_SMP]] = w
            s[N_SMP] += 1
        if ts >= warm:
            f[SAMPLE_SUM], f[SAMPLE_C] = add(f[SAMPLE_SUM], f[SAMPLE_C], w, neumaier)
            s[N_SAMPLES] += 1
        ts += every
    s[NEXT_SAMPLE] = ts
    ts = s[NEXT_TAIL]
    while ts <= t and ts < end:
        if s[N_TAIL] == p[TAIL_CAP]:  # as above
            s[OVERFLOW] = FULL
            return
        f[p[TAIL_AT] + s[N_TAIL]] = wellbeing_at(s, q, ts, tick_ms, neumaier)
        s[N_TAIL] += 1
        ts += p[TAIL_EVERY]
    s[NEXT_TAIL] = ts


@njit(cache=True, error_model="numpy")
def sync(s, f, p, q):
    """ExactClock.sync: every tick up to now, in closed form (the samples due first)."""
    t = s[NOW]
    if t >= s[NEXT_SAMPLE] or t >= s[NEXT_TAIL]:
        samples_upto(s, f, p, q, t)
    now_tick = t // p[TICK_MS]
    k = now_tick - s[TICK]
    if k:
        for i in range(6):
            x = s[V + i] + k * s[R + i]
            if x < s[LO + i]:
                x = s[LO + i]
            elif x > s[HI + i]:
                x = s[HI + i]
            s[V + i] = x
        s[TICK] = now_tick


@njit(cache=True, error_model="numpy")
def set_rate(s, f, p, q, i, rate):
    """ExactClock.set_rate: variable i's rate from the next tick on."""
    sync(s, f, p, q)
    s[R + i] = rate


@njit(cache=True, error_model="numpy")
def deficits(s, f, q, into):
    """Motivation._synced_deficits, into ``f[into:into + 4]`` (the clock synced)."""
    for i in range(4):
        f[into + i] = abs(s[V + i] / FIXED - q[IDEAL + i])


@njit(cache=True, error_model="numpy")
def boosted(p, q, i, d, v4, v5):
    """Eq. 7 for motivation i (drives.motivation of its stimuli's sum, from 0.0)."""
    if not (p[BOOST_USER + i] or p[BOOST_MUSIC + i]):
        return d
    total = 0.0
    if p[BOOST_USER + i]:
        total += v4 / FIXED
    if p[BOOST_MUSIC + i]:
        total += v5 / FIXED
    return d + d * total / q[DIVISOR + i]


@njit(cache=True, error_model="numpy")
def decide(s, f, p, q):
    """Motivation._decide_synced: Eq. 7 on the deficits in ``f[DEFICIT:]`` and D-3; the
    dominant motivation (-1: none yet)."""
    m0, m1, m2, m3 = f[DEFICIT], f[DEFICIT + 1], f[DEFICIT + 2], f[DEFICIT + 3]
    v4, v5 = s[V + 4], s[V + 5]
    if v4 != 0 or v5 != 0:  # else every motivation is its deficit
        m0 = boosted(p, q, 0, m0, v4, v5)
        m1 = boosted(p, q, 1, m1, v4, v5)
        m2 = boosted(p, q, 2, m2, v4, v5)
        m3 = boosted(p, q, 3, m3, v4, v5)
    threshold = q[THRESHOLD]
    previous = s[DOM]
    if p[HYSTERESIS] and previous >= 0:  # drives.dominant, "hysteresis"
        best, value = -1, -np.inf
        for i in range(4):
            x = m0 if i == 0 else m1 if i == 1 else m2 if i == 2 else m3
            if i == previous:
                x = x + threshold
            if x > value:
                best, value = i, x
        s[DOM] = best
        return best
    best, value = 0, m0
    if m1 > value:
        best, value = 1, m1
    if m2 > value:
        best, value = 2, m2
    if m3 > value:
        best, value = 3, m3
    if value > threshold:
        s[DOM] = best
    return s[DOM]


# ------------------------------------------------------------------ perception


@njit(cache=True, error_model="numpy", inline="always")
def next_burst(s, p, q, blocks, bursts, k, e1, e2):
    """RandomBursts._next of the exponentials ``e1`` (gap) and ``e2`` (burst), or the next row
    of a table of bursts drawn beforehand."""
    if p[SEQ_MODE + k] == RANDOM_BURSTS:
        start = s[B_END + k] + round(q[GAP_MEAN + k] * e1)
        s[B_START + k] = start
        s[B_END + k] = start + max(1, round(q[BURST_MEAN + k] * e2))
    elif p[SEQ_MODE + k] == TABLE_BURSTS:
        j = s[B_INDEX + k] + 1
        s[B_INDEX + k] = j
        s[B_START + k] = bursts[p[SEQ_OFFSET + k] + j, 0]
        s[B_END + k] = bursts[p[SEQ_OFFSET + k] + j, 1]


@njit(cache=True, error_model="numpy")
def no_burst_yet(s, p):
    """Each sequence before its first burst. The SimPy path draws a random sequence's first
    burst when it is built; here it is drawn at the sequence's first use (a sensor's look
    finds its end at 0, not after now). Its draws come from its own stream alone, so they are
    the same draws (and a table's first row is the same row)."""
    for k in range(4):
        if p[SEQ_MODE + k] == NO_BURSTS:
            s[B_START + k] = NEVER
            s[B_END + k] = NEVER
        else:
            s[B_START + k] = 0
            s[B_END + k] = 0
            s[B_INDEX + k] = -1


# ------------------------------------------------------------------ needs (D-6, D-19)


@njit(cache=True, error_model="numpy")
def needs_met(s, p, b):
    """Robot.needs_met."""
    truth = p[NEED_TRUTH]
    if p[NEED_USER + b] and not (s[PERC] and (s[PRESENT] > 0 or not truth)):
        return False
    return not (p[NEED_MUSIC + b] and not (s[PERC + 1] and (s[MUSIC_ON] or not truth)))


@njit(cache=True, error_model="numpy")
def truly_gone(s, p, b):
    """The thing behaviour ``b`` needs truly gone (the person, the music), under
    ``present_and_perceived``: Robot._check_needs's verdict while a sensor is within its hold."""
    if not p[NEED_TRUTH]:
        return False
    return (p[NEED_USER + b] and s[PRESENT] <= 0) or (p[NEED_MUSIC + b] and not s[MUSIC_ON])


# ------------------------------------------------------------------ behaviours


@njit(cache=True, error_model="numpy", inline="always")
def duration_of(p, q, b, x):
    """Robot._samplers[b]() of the variate ``x`` it draws (DURATION_BLOCK), and D-20's scale;
    or where the SimPy path raises, the error's code (EXP_RANGE: ``math.exp`` out of range;
    INFINITE: an infinite duration rounded). Rounded as ``round`` rounds (half to even),
    in floats, so a finite duration beyond the int64 range is kept as LONGEST: it ends after
    any run's end, as the SimPy path's Python integer does."""
    kind = p[DUR_KIND + b]
    if kind == LOGNORMAL:
        e = math.exp(q[DUR_B + b] * x)
        if e == math.inf:
            return EXP_RANGE
        v = q[DUR_A + b] * e
    elif kind == UNIFORM:
        v = q[DUR_A + b] + q[DUR_B + b] * x
    elif kind == EXPONENTIAL:
        v = q[DUR_A + b] * x
    else:
        v = q[DUR_A + b]
    if v == math.inf:
        return INFINITE
    d = max(1.0, np.rint(v))
    if p[SCALED]:
        v = d * q[DUR_SCALE]
        if v == math.inf:
            return INFINITE
        d = max(1.0, np.rint(v))
    return np.int64(d) if d < LONGEST else LONGEST


@njit(cache=True, error_model="numpy")
def reward(f, motivation, seconds, rest, neumaier):
    """Eq. 9 on success (drives.reward), of the deficits at the start and now."""
    total, c = 0.0, 0.0
    delta_m = 0.0
    for i in range(4):
        x = f[BEFORE + i] - f[DEFICIT + i]
        if i == motivation:
            delta_m = x
        total, c = add(total, c, x, neumaier)
    total = total_of(total, c)
    if rest:
        total -= delta_m
    return (0.5 * delta_m + 0.5 * total) / seconds
