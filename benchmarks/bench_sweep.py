"""Benchmark: ``minisim sweep`` throughput on local worker processes.

1. ``--runs`` (200) five-day lockdown runs, shared mode, no traces, on every core: the wall time
   of the whole sweep (worker start-up, dispatch and the fsynced results file included), and
   where the time goes per run (in the worker: simulation, summary; outside it: the rest).
2. The speedup of 2 workers over 1 on a smaller batch (``--batch`` runs, ``--repeats`` times each,
   interleaved so machine noise hits both alike): median wall times and their ratio. The batch
   must be long against the pool's start-up, which does not parallelise: 100 five-day runs are
   about 7 s of work since runs take 0.07 s in the compiled loop (20 runs were 8 s at 0.4 s a
   run, and are now 1.5 s, a fifth of it the start-up). Beside it,
   the same ratio for a bare busy loop in 1 and 2 processes, measured just before each pair: the
   parallelism the machine actually offered (on a shared VM it is often well below 2).

Targets on a 2-core machine: part 1 under 2 minutes, part 2 at least 1.8x.

    python benchmarks/bench_sweep.py [--runs 200] [--batch 100] [--repeats 3] [--duration 5d]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from minisim.runner import backends as bk
from minisim.runner import results as rf
from minisim.studies.sweep import runs as sw
from minisim.studies.sweep.file import load_sweep

ROOT = Path(__file__).resolve().parent.parent
LOCKDOWN = ROOT / "scenarios" / "lockdown-house.toml"


def _burn(n: int) -> float:
    t0 = time.perf_counter()
    x = 0
    for i in range(n):
        x += i * i
    return time.perf_counter() - t0


def machine_ratio(n: int = 10_000_000) -> float:
    """Wall time of two busy loops one after the other over two at once (2.0: two free cores)."""
    from concurrent.futures import ProcessPoolExecutor

    with ProcessPoolExecutor(2) as pool:
        list(pool.map(_burn, [1000, 1000]))  # start both processes first
        t0 = time.perf_counter()
        list(pool.map(_burn, [n]))
        list(pool.map(_burn, [n]))
        serial = time.perf_counter() - t0
        t0 = time.perf_counter()
        list(pool.map(_burn, [n, n]))
        return serial / (time.perf_counter() - t0)


def sweep_file(folder: Path, seeds: int, duration: str) -> Path:
    path = folder / f"bench-{seeds}.toml"
    path.write_text(
        f'name = "bench"\nscenario = "{LOCKDOWN}"\nseeds = {seeds}\n'
        f'[set]\nduration = "{duration}"\n'
    )
    return path


def timed_sweep(path: Path, out: Path, workers: int) -> tuple[float, list[dict]]:
    """Wall time of a whole sweep (from the pool's creation to the last row) and its rows."""
    sweep = load_sweep(path)
    results = rf.ResultsFile.open(out / sw.RESULTS, [r.key for r in sweep.runs()], resume=False)
    t0 = time.perf_counter()
    try:
        outcome = sw.run_sweep(sweep, results, bk.ProcessBackend(workers))
    finally:
        results.close()
    elapsed = time.perf_counter() - t0
    assert outcome.ran == len(sweep.runs()) and outcome.errors == 0, outcome
    rows, _ = rf.read_rows(out / sw.RESULTS)
    return elapsed, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=200)
    parser.add_argument("--batch", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--duration", default="5d")
    parser.add_argument("--workers", type=int, default=bk.default_workers())
    parser.add_argument("--skip-throughput", action="store_true")
    args = parser.parse_args()
    # Other work on the machine shows here: the load before each measurement.
    print(f"{os.cpu_count()} cores; load average {os.getloadavg()[0]:.2f}")

    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if not args.skip_throughput:
            path = sweep_file(folder, args.runs, args.duration)
            elapsed, rows = timed_sweep(path, folder / "throughput", args.workers)
            run_wall = [r["wall_seconds"] for r in rows]
            cpu = sum(r["cpu_seconds"] for r in rows) / sum(run_wall)
            sim_wall = [r["sim_wall_seconds"] for r in rows]
            size = (folder / "throughput" / sw.RESULTS).stat().st_size / len(rows)
            busy = sum(run_wall)
            print(
                f"{args.runs} runs of {args.duration} (lockdown house, shared mode, no traces) "
                f"on {args.workers} workers: {elapsed:.1f} s "
                f"({args.runs / elapsed:.2f} runs/s; target < 120 s)"
            )
            print(
                f"  per run in its worker: {statistics.mean(run_wall):.3f} s "
                f"(simulation {statistics.mean(sim_wall):.3f} s, summary and row "
                f"{statistics.mean(run_wall) - statistics.mean(sim_wall):.3f} s); the workers got "
                f"{cpu:.0%} of a core each (CPU / wall time)"
            )
            print(
                f"  outside the workers (start-up, dispatch, pickling, results file) "
                f"per run: {(elapsed * args.workers - busy) / args.runs:.3f} worker-s; "
                f"row size {size:.0f} bytes"
            )

        path = sweep_file(folder, args.batch, args.duration)
        times: dict[int, list[float]] = {1: [], 2: []}
        share: dict[int, list[float]] = {1: [], 2: []}
        loads, machine = [], []
        for repeat in range(args.repeats):
            machine.append(machine_ratio())
            for workers in (1, 2):
                loads.append(os.getloadavg()[0])
                elapsed, rows = timed_sweep(path, folder / f"speedup-{workers}-{repeat}", workers)
                times[workers].append(elapsed)
                share[workers].append(
                    sum(r["cpu_seconds"] for r in rows) / sum(r["wall_seconds"] for r in rows)
                )
        one, two = statistics.median(times[1]), statistics.median(times[2])
        pairs = [a / b for a, b in zip(times[1], times[2], strict=True)]
        print(
            f"speedup on {args.batch} runs of {args.duration}, median of {args.repeats}: "
            f"1 worker {one:.2f} s, 2 workers {two:.2f} s, ratio {one / two:.2f}x "
            "(target >= 1.8x)"
        )
        print(
            f"  all: 1 worker {[round(t, 2) for t in times[1]]}, "
            f"2 workers {[round(t, 2) for t in times[2]]}; load averages before them "
            f"{[round(x, 2) for x in loads]}"
        )
        print(
            "  the machine's own ratio (a busy loop, 1 vs 2 processes) before each pair: "
            f"{[round(x, 2) for x in machine]}"
        )
        print(
            f"  ratio per pair {[round(x, 2) for x in pairs]} (median "
            f"{statistics.median(pairs):.2f}x); share of a core the workers got (CPU / wall "
            f"time of their runs): 1 worker {[round(x, 2) for x in share[1]]}, 2 workers "
            f"{[round(x, 2) for x in share[2]]}"
        )


if __name__ == "__main__":
    main()
