"""Benchmark: ``minisim reproduce`` as the CLI runs it, 20 seeds x 5 days x the main readings.

Times the two phases (the runs in worker processes; the claims, report and figures) and the
whole, median of several repeats, and compares with one plain 5-day run in this process (the
work a reading's seed costs without pools, series or figures).

    python benchmarks/bench_reproduce.py [--repeats 3] [--seeds 20] [--workers N]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.studies.reproduction import reproduce

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "lockdown-house.toml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--seeds", type=int, default=20)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    readings = {r: reproduce.READINGS[r] for r in reproduce.DEFAULT_READINGS}
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    simulation.run(load_scenario(SCENARIO), 0)
    single = time.perf_counter() - t0
    runs_t, outputs_t, total_t = [], [], []
    for _ in range(args.repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            by = reproduce.run_readings(SCENARIO, readings, seeds, args.workers)
            t1 = time.perf_counter()
            reproduce.write_outputs(Path(tmp), "lockdown-house", len(seeds), by, args.workers)
            t2 = time.perf_counter()
        runs_t.append(t1 - t0)
        outputs_t.append(t2 - t1)
        total_t.append(t2 - t0)
    runs = sum(3 if r == "D-13 twins" else 1 for r in readings) * len(seeds)
    print(f"{len(seeds)} seeds x {len(readings)} readings ({runs} robot-runs of 5 days)")
    print(f"  one plain run in this process       {single:7.2f} s (baseline)")
    print(f"  runs (worker processes)     median {statistics.median(runs_t):7.2f} s")
    print(f"  claims, report, figures     median {statistics.median(outputs_t):7.2f} s")
    total = statistics.median(total_t)
    print(f"  total                       median {total:7.2f} s  ({total / single:.0f} x baseline)")


if __name__ == "__main__":
    main()
