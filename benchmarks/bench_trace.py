"""Benchmark: the 5-day lockdown run with and without the MCAP trace, in one process.

Prints the median wall time of several runs without the trace and with it (simulation plus
writer, file finished and renamed), the ratio, the CPU times, the cost per message, the file's
size and the messages per topic. Runs are interleaved so that machine noise hits both alike.
The CPU times (this process; the writing process) say what the wall time will be on an
otherwise idle machine with two cores (about the larger of the two): on a shared machine the
writing process waits for a core (``os.getloadavg()`` is printed).

A control, interleaved with the pairs: two untraced runs at once, in two processes. The CPU
time of the slower one over that of the untraced run alone says how much one core slows while
the other works, whatever runs on it (a virtual machine's cores may share a physical core, its
caches, or the host with other machines); a traced run keeps both cores busy, so it slows too.
Its two processes may slow more than that: they share more than two copies of the simulation
(the records' bytes, the writer's buffers in the shared cache). docs/trace-speed.md compares
their CPU times with their instruction counts.

A disk busy writing back other data holds up the traced run (its writing process waits in
``write()``, then the run waits for it) while the CPU times stay as they were: ``--dir``
puts the trace elsewhere (``/dev/shm`` keeps the disk out of the measurement).

    python benchmarks/bench_trace.py [--repeats 5] [--scenario PATH] [--dir DIR]
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import statistics
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from minisim.scenario import load_scenario
from minisim.sim import simulation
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


def _untraced_cpu(scenario, conn) -> None:
    cpu = time.process_time()
    simulation.run(scenario, 0)
    conn.send(time.process_time() - cpu)


def two_at_once(ctx, scenario) -> float:
    """CPU seconds of the slower of two untraced runs made at the same time, each in a
    process of its own (started for it: no pool's threads left in this process to disturb
    the other runs)."""
    pipes = [ctx.Pipe(duplex=False) for _ in range(2)]
    workers = [ctx.Process(target=_untraced_cpu, args=(scenario, w)) for _, w in pipes]
    for worker in workers:
        worker.start()
    cpu = [r.recv() for r, _ in pipes]
    for worker in workers:
        worker.join()
    return max(cpu)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--dir",
        type=Path,
        default=None,
        help="where the trace is written (default: a temporary directory)",
    )
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats must be at least 1, got {args.repeats}")
    if args.dir is not None and not args.dir.is_dir():
        parser.error(f"--dir {args.dir}: not a directory")
    scenario = load_scenario(args.scenario)
    load_before = os.getloadavg()[0]
    with tempfile.TemporaryDirectory(dir=args.dir) as tmp:
        path = Path(tmp) / "bench.mcap"
        bare, with_trace, both = [], [], []
        ctx = mp.get_context("fork" if "fork" in mp.get_all_start_methods() else "spawn")
        for _ in range(args.repeats):  # interleaved so machine noise hits all alike
            bare.append(timed(lambda: simulation.run(scenario, 0))[:2])
            wall, cpu, child, messages = timed(lambda: traced(scenario, path))
            with_trace.append((wall, cpu, child))
            both.append(two_at_once(ctx, scenario))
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
    slowdown = statistics.median(both) / c_bare
    print(
        f"control       : two untraced runs at once take {slowdown:.2f}x the CPU of one alone "
        f"(the slower of the two; {min(both) / c_bare:.2f}x to {max(both) / c_bare:.2f}x)"
    )
    print(f"trace file    : {size / 1e6:.2f} MB, {messages} messages")
    for topic, n in sorted(counts.items()):
        print(f"  {topic:32s} {n:7d}")


if __name__ == "__main__":
    main()
