"""Benchmark: the 5-day lockdown run with and without the MCAP trace.

Prints the median wall time of several runs without the trace, with the trace (simulation plus
writer, file finished), the ratio, the file's size and the messages per topic.

    python benchmarks/bench_trace.py [--repeats 5] [--scenario PATH]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from minisim import simulation
from minisim.scenario import load_scenario
from minisim.trace.writer import TraceWriter

ROOT = Path(__file__).resolve().parent.parent


def traced(scenario, path: Path) -> tuple[float, int]:
    t0 = time.perf_counter()
    with TraceWriter(path, scenario, seed=0, mode=scenario.learning.mode) as writer:
        simulation.run(scenario, 0, subscribers=[writer])
    return time.perf_counter() - t0, writer.messages


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.mcap"
        bare, with_trace = [], []
        for _ in range(args.repeats):  # interleaved so machine noise hits both alike
            t0 = time.perf_counter()
            simulation.run(scenario, 0)
            bare.append(time.perf_counter() - t0)
            seconds, messages = traced(scenario, path)
            with_trace.append(seconds)
        size = path.stat().st_size
        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        counts = {
            ch.topic: summary.statistics.channel_message_counts.get(cid, 0)
            for cid, ch in summary.channels.items()
        }
    t_bare, t_trace = statistics.median(bare), statistics.median(with_trace)
    print(f"scenario {scenario.name}, seed 0, {args.repeats} runs each (medians)")
    print(f"without trace : {t_bare:.3f} s")
    print(
        f"with trace    : {t_trace:.3f} s  ({t_trace / t_bare:.2f}x; writer share "
        f"{t_trace - t_bare:.3f} s, {1e6 * (t_trace - t_bare) / messages:.1f} µs per message)"
    )
    print(f"trace file    : {size / 1e6:.2f} MB, {messages} messages")
    for topic, n in sorted(counts.items()):
        print(f"  {topic:32s} {n:7d}")


if __name__ == "__main__":
    main()
