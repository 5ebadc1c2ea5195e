"""Benchmark: the 5-day lockdown run with and without the MCAP trace, in one process.

Prints the median wall time of several runs without the trace and with it (simulation plus
writer, file finished and renamed), the ratio, the CPU times, the cost per message, the file's
size and the messages per topic. Runs are interleaved so that machine noise hits both alike.
The CPU times (this process; the writing process) say what the wall time will be on an
otherwise idle machine with two cores (about the larger of the two): on a shared machine the
writing process waits for a core (``os.getloadavg()`` is printed).

    python benchmarks/bench_trace.py [--repeats 5] [--scenario PATH]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from minisim import simulation
from minisim.scenario import load_scenario
from minisim.trace.writer import TraceWriter

ROOT = Path(__file__).resolve().parent.parent


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(run) -> tuple[float, float, float, object]:
    """Wall and CPU seconds of ``run()`` (CPU: this process with all its threads, and its
    finished children: the writing process) and its result."""
    wall, cpu, children = time.perf_counter(), time.process_time(), _children_cpu()
    result = run()
    return (
        time.perf_counter() - wall,
        time.process_time() - cpu,
        _children_cpu() - children,
        result,
    )


def traced(scenario, path: Path) -> int:
    with TraceWriter(path, scenario, seed=0, mode=scenario.learning.mode) as writer:
        simulation.run(scenario, 0, subscribers=[writer])
    return writer.messages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        bare, with_trace = [], []
        for _ in range(args.repeats):  # interleaved so machine noise hits both alike
            bare.append(timed(lambda: simulation.run(scenario, 0))[:2])
            wall, cpu, child, messages = timed(lambda: traced(scenario, path))
            with_trace.append((wall, cpu, child))
        size = path.stat().st_size
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        counts = {
            ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
            for cid, ch in summary.channels.items()
        }
    t_bare = statistics.median(w for w, _ in bare)
    t_trace = statistics.median(w for w, _, _ in with_trace)
    c_bare = statistics.median(c for _, c in bare)
    c_trace = statistics.median(c for _, c, _ in with_trace)
    c_child = statistics.median(c for _, _, c in with_trace)
    print(f"scenario {scenario.name}, seed 0, {args.repeats} runs each (medians)")
    print(f"load average  : {load_before:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"without trace : {t_bare:.3f} s  (CPU {c_bare:.3f} s)")
    extra, extra_cpu = t_trace - t_bare, c_trace - c_bare
    print(f"with trace    : {t_trace:.3f} s  {t_trace / t_bare:.2f}x")
    # Each traced run over the untraced run just before it: on a machine whose speed drifts,
    # the spread says how far the ratio above can be trusted.
    pairs = sorted(w / b for (w, *_), (b, _) in zip(with_trace, bare, strict=True))
    print(f"  per pair    : {pairs[0]:.2f}x to {pairs[-1]:.2f}x")
    print(
        f"  CPU         : {c_trace:.3f} s in this process ({c_trace / c_bare:.2f}x), "
        f"{c_child:.3f} s in the writing process ({c_child / c_bare:.2f}x)"
    )
    print(
        f"per message   : {1e6 * extra / messages:.2f} µs of wall time; CPU "
        f"{1e6 * extra_cpu / messages:.2f} µs here, {1e6 * c_child / messages:.2f} µs in the "
        "writing process"
    )
    print(f"trace file    : {size / 1e6:.2f} MB, {messages} messages")
    for topic, n in sorted(counts.items()):
        print(f"  {topic:32s} {n:7d}")


if __name__ == "__main__":
    main()
