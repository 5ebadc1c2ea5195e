"""Benchmark: the 5-day lockdown scenario, shared mode, three learners, no trace.

Prints the median wall time of several runs for the exact integrator (D-1's default) and the tick
integrator, their ratio, and a bare SimPy process that only ticks every 0.2 s for the same
simulated time (the floor any tick-by-tick design pays), all measured in this process.

    python benchmarks/bench_run.py [--repeats 5] [--tick-repeats 3] [--scenario PATH]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import attrs
import simpy

from minisim.scenario import load_scenario
from minisim.sim import simulation

ROOT = Path(__file__).resolve().parent.parent


def bare_ticks(duration_ms: int, tick_ms: int) -> float:
    env = simpy.Environment()

    def ticker():
        while True:
            yield env.timeout(tick_ms)

    env.process(ticker())
    t0 = time.perf_counter()
    env.run(until=duration_ms)
    return time.perf_counter() - t0


def timed(scenario, seed: int) -> tuple[float, int]:
    """The simulation's own wall time (RunResult.wall_seconds) and its number of behaviours."""
    result = simulation.run(scenario, seed)
    return result.wall_seconds, result.robots["robot"].tally.actions


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--tick-repeats", type=int, default=3)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    exact = attrs.evolve(scenario, model=attrs.evolve(scenario.model, integrator="exact"))
    tick = attrs.evolve(scenario, model=attrs.evolve(scenario.model, integrator="tick"))

    days = scenario.duration_ms / 86_400_000
    print(f"scenario {scenario.name}: {days:g} simulated days, shared mode, no trace")
    # Interleaved, same seeds for both integrators (they give the same run, D-1), so machine
    # noise hits both alike.
    exact_t, tick_t, bare_t, steps = [], [], [], 0
    for i in range(args.repeats):
        t, steps = timed(exact, i)
        exact_t.append(t)
        if i < args.tick_repeats:
            tick_t.append(timed(tick, i)[0])
            bare_t.append(bare_ticks(scenario.duration_ms, scenario.model.tick_ms))
    t_exact = statistics.median(exact_t)
    print(
        f"exact integrator : median {t_exact:.3f} s over {args.repeats} runs "
        f"({steps} behaviours in the last run, {1e6 * t_exact / steps:.1f} µs per behaviour)"
    )
    if tick_t:
        t_tick, t_bare = statistics.median(tick_t), statistics.median(bare_t)
        print(f"tick integrator  : median {t_tick:.3f} s over {len(tick_t)} runs")
        print(f"bare SimPy ticks : median {t_bare:.3f} s (a process that only waits 0.2 s)")
        print(f"ratio tick/exact : {t_tick / t_exact:.1f}x")
        print(f"ratio bare-ticks/exact: {t_bare / t_exact:.1f}x")


if __name__ == "__main__":
    main()
