"""The exact clock (D-1) against the tick-by-tick arithmetic: rates changed after a sync or one
variable at a time (set_rate), bounds reached, left and pushed into, lazy readers (on_due)."""

from __future__ import annotations

import random

import pytest
import simpy

from minisim.sim.clock import ExactClock, ExactClock6, TickClock


class Reference:
    """Ticks applied one at a time with clipping, rates changed between ticks."""

    def __init__(self, values, lo, hi):
        self.values, self.lo, self.hi = list(values), lo, hi
        self.rates = [0] * len(values)
        self.tick = 0

    def to(self, tick):
        while self.tick < tick:
            for i, r in enumerate(self.rates):
                x = self.values[i] + r
                self.values[i] = min(self.hi[i], max(self.lo[i], x))
            self.tick += 1


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("kind", [ExactClock, ExactClock6, TickClock])
def test_the_clock_is_the_tick_by_tick_arithmetic(seed, kind):
    rng = random.Random(seed)
    n, tick_ms = 6, 200
    lo, hi = [0, -50, 0, 10, 0, 0], [100, 50, 1000, 20, 7, 100]
    start = [rng.randint(a, b) for a, b in zip(lo, hi, strict=True)]
    env = simpy.Environment()
    clock = kind(env, tick_ms, start, lo, hi)
    ref = Reference(start, lo, hi)
    sample_every = rng.choice([200, 1000, 333, 5000])
    samples = []
    if kind is not TickClock:
        clock.due_ms = 0

        def due(t):
            # The values at each sample instant up to t, from the clock as the last sync left
            # it: the closed form the lazy samples use.
            while clock.due_ms <= t:
                k = clock.due_ms // tick_ms - clock.tick
                xs = [clock.values[i] + k * clock.rates[i] for i in range(n)]
                xs = [min(h, max(lo_, x)) for x, lo_, h in zip(xs, lo, hi, strict=True)]
                samples.append((clock.due_ms, xs))
                clock.due_ms += sample_every

        clock.on_due = due
    expected_samples = []
    next_sample = 0
    for _ in range(600):
        dt = rng.choice([0, 0, 1, 50, 199, 200, 201, 400, 1000, 7_000])
        target = env.now + dt
        # The reference passes every tick (and sample instant) on the way, as time moves.
        while next_sample <= target:
            ref.to(next_sample // tick_ms)
            expected_samples.append((next_sample, list(ref.values)))
            next_sample += sample_every
        if dt:
            env.run(until=target)
        ref.to(env.now // tick_ms)
        op = rng.random()
        rate = rng.choice([0, 1, -1, 3, -7, 40, -40, 500, -500])
        i = rng.randrange(n)
        if op < 0.45:
            clock.set_rate(i, rate)
            ref.rates[i] = rate
        elif op < 0.75:
            clock.sync()
            clock.rates[i] = rate
            ref.rates[i] = rate
        else:
            clock.sync()
            assert clock.values == ref.values, env.now
            assert clock.tick == ref.tick
    clock.sync()
    assert clock.values == ref.values
    if kind is not TickClock:
        got = dict((t, xs) for t, xs in samples)
        assert got == {t: xs for t, xs in expected_samples if t <= env.now}


def test_set_rate_leaves_a_bound_it_sat_on_and_stays_on_one_it_is_pushed_into():
    env = simpy.Environment()
    clock = ExactClock(env, 200, [0, 100], [0, 0], [100, 100])
    clock.rates[:] = [-5, 5]
    env.run(until=1_000)
    clock.sync()
    assert clock.values == [0, 100]  # both pushed into their bounds
    env.run(until=1_100)
    clock.set_rate(0, 3)  # leaves 0 from the next tick (tick 6 at 1200 ms)
    clock.set_rate(1, 7)  # still pushed into 100
    env.run(until=1_150)
    clock.sync()  # the same tick as the change: nothing moved yet
    assert clock.values == [0, 100]
    env.run(until=1_600)
    clock.sync()
    assert clock.values == [9, 100]  # ticks 6, 7, 8
