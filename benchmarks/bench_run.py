"""Benchmark: the 5-day lockdown scenario, shared mode, three learners, no trace.

Prints the median wall time of several runs for the exact integrator (D-1's default) and the tick
integrator, their ratio, and a bare SimPy process that only ticks every 0.2 s for the same
simulated time (the floor any tick-by-tick design pays), all measured in this process.

Then issue 30's ratios, each against that bare clock: the whole ``minisim run`` (a process of
its own: start-up with the package's bytecode cached, the run, judging the greedy policies, the
trace), the same with ``--no-trace``, and the simulation alone, on the SimPy path and in the
compiled loop (an untraced run in a sweep's or a study's worker,
``Simulation(engine="kernel")``; loaded before timing, its load given beside); the share of the
run that judging takes (the same run with ``metrics.judge_households = 0``, in this process) and
the trace's cost (with / without, whole processes). Last, the floor of a traced run: the trace's
writing alone (what the writing process does for one run's records, decoding them included, here
in this process), which a traced ``minisim run`` waits for whatever the simulation costs.

    python benchmarks/bench_run.py [--repeats 5] [--tick-repeats 3] [--scenario PATH]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import attrs
import simpy

from minisim.model.config import Scenario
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


def timed(scenario, seed: int, engine: str = "simpy") -> tuple[float, int]:
    """The simulation's own wall time (RunResult.wall_seconds) and its number of behaviours."""
    result = simulation.run(scenario, seed, engine=engine)
    return result.wall_seconds, result.robots["robot"].tally.actions


def kernel_times(scenario, repeats: int) -> tuple[float, float]:
    """The compiled loop's load (numba and the cached loop, the first run's extra) and its
    median run of the same seeds."""
    t0 = time.perf_counter()
    first, _ = timed(scenario, 0, "kernel")
    load = time.perf_counter() - t0
    runs = [timed(scenario, i, "kernel")[0] for i in range(repeats)]
    return load - min(runs), statistics.median(runs)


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
        ratios(args, scenario, t_exact, t_bare)


#: The processes' environment: a user's Python caches the package's bytecode, so the start-up
#: measured is theirs even where PYTHONDONTWRITEBYTECODE is set (then every start would
#: compile every module of the package again: about 0.1 s more here).
_USER_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}


def whole_run(path: Path, *extra: str) -> float:
    """``minisim run`` as a user runs it, in a fresh process: its wall time."""
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        subprocess.run(
            [
                sys.executable,
                "-m",
                "minisim",
                "run",
                str(path),
                "--quiet",
                "--out",
                str(Path(tmp) / "run.mcap"),
                *extra,
            ],
            check=True,
            capture_output=True,
            env=_USER_ENV,
        )
        return time.perf_counter() - t0


def judged(path: Path, seed: int, households: int | None) -> float:
    """The runner's wall time for one run with its judging (or with none: ``0``)."""
    from minisim import runner

    overrides = {} if households is None else {"metrics.judge_households": households}
    spec = runner.RunSpec(load_scenario(path, overrides), seed)
    t0 = time.perf_counter()
    runner.execute(spec)
    return time.perf_counter() - t0


def writing_alone(scenario: Scenario, repeats: int) -> tuple[float, int]:
    """The trace writer's own work for one run's records: the writing process's loop (decode,
    handle, finish the file) with its garbage-collector setting, fed one run's batches."""
    import gc

    import msgspec

    from minisim import events as ev
    from minisim.trace.core import _Core

    records: list = []
    simulation.Simulation(scenario, 0, subscribers=[records.append]).run()
    records = [r for r in records if type(r) is not ev.Sample]  # the writer ignores them
    encode = msgspec.msgpack.Encoder().encode
    batches = [encode(records[i : i + 2048]) for i in range(0, len(records), 2048)]
    decode = msgspec.msgpack.Decoder(list[ev.Record]).decode
    times, messages = [], 0
    threshold = gc.get_threshold()
    gc.set_threshold(50_000, 50, 100)  # the writing process's (minisim.trace.writing_process)
    try:
        for _ in range(repeats):
            with tempfile.TemporaryDirectory() as tmp:
                t0 = time.perf_counter()
                core = _Core(Path(tmp) / "run.mcap", scenario, seed=0, mode="shared")
                handlers = core.handlers
                for data in batches:
                    for record in decode(data):
                        handlers[type(record)](record)
                core.finish()
                times.append(time.perf_counter() - t0)
                messages = core.messages
    finally:
        gc.set_threshold(*threshold)
    return statistics.median(times), messages


def ratios(args, scenario, t_sim: float, t_bare: float) -> None:
    """Issue 30's figures, interleaved so that machine noise hits them alike."""
    traced, untraced, with_judge, without_judge = [], [], [], []
    whole_run(args.scenario, "--no-trace")  # the bytecode cached, as after a user's first run
    for i in range(args.repeats):
        traced.append(whole_run(args.scenario))
        untraced.append(whole_run(args.scenario, "--no-trace"))
        with_judge.append(judged(args.scenario, i, None))
        without_judge.append(judged(args.scenario, i, 0))
    t_run, t_untraced = statistics.median(traced), statistics.median(untraced)
    t_judge = statistics.median(with_judge) - statistics.median(without_judge)
    exact = attrs.evolve(scenario, model=attrs.evolve(scenario.model, integrator="exact"))
    t_load, t_kernel = kernel_times(exact, args.repeats)
    print(f"issue 30's ratios (medians of {args.repeats}; bare clock {t_bare:.3f} s):")
    print(f"  minisim run, whole process  : {t_run:.3f} s  {t_run / t_bare:.2f}x (target 0.35x)")
    print(f"  the same with --no-trace    : {t_untraced:.3f} s  {t_untraced / t_bare:.2f}x")
    print(f"  the simulation alone, SimPy : {t_sim:.3f} s  {t_sim / t_bare:.2f}x (target 0.15x)")
    print(
        f"  ... in the compiled loop    : {t_kernel:.3f} s  {t_kernel / t_bare:.2f}x "
        f"(target 0.15x; loading it once: {t_load:.2f} s)"
    )
    print(
        f"  judging the greedy policies : {t_judge:.3f} s, {t_judge / t_run:.0%} of the run"
        " (target 15%)"
    )
    print(f"  the trace, whole processes  : {t_run / t_untraced:.2f}x without it (target 1.3x)")
    t_write, messages = writing_alone(exact, args.repeats)
    print(
        f"  floor of a traced run: the trace's writing alone, {messages} messages: "
        f"{t_write:.3f} s  {t_write / t_bare:.2f}x"
    )


if __name__ == "__main__":
    main()
