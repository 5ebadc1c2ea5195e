"""Benchmark: policy evaluation and the oracle on the lockdown house.

Prints, measured in this process (medians of several runs):

- a fixed-policy one-day run (the paper's policy, no learner), against the baseline of the same
  day with the three learners (what ``minisim run`` costs per simulated day), on the SimPy
  path and in the compiled loop (:mod:`minisim.sim.kernel`, the same figures), and the
  compiled loop's cost to load in a fresh process;
- one oracle evaluation task (a chunk of 8 policies on one seed, one day): per robot-day;
- optionally (``--oracle``) a whole ``minisim oracle`` search, 4 seeds x 1 day, on the process
  pool (``--workers``), its wall time and how many policies it evaluated.

    python benchmarks/bench_evaluate.py [--repeats 7] [--oracle] [--workers N]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from minisim.model.spaces import PAPER_POLICY
from minisim.runner import policy_value as ev
from minisim.scenario import load_scenario
from minisim.sim import simulation

ROOT = Path(__file__).resolve().parent.parent
SCENARIO = ROOT / "scenarios" / "lockdown-house.toml"


def median_wall(make, repeats: int) -> float:
    times = []
    for seed in range(repeats):
        t0 = time.perf_counter()
        make(seed)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _load_seconds() -> float:
    """A fresh process's cost to import and load the compiled loop (numba, its cache)."""
    code = (
        "import time; t = time.perf_counter(); from minisim.sim.kernel.fixed import warm; "
        "warm(); print(time.perf_counter() - t)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    return float(out.stdout)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--oracle", action="store_true", help="also time a whole oracle search")
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    day = load_scenario(SCENARIO, {"duration": "1d"})
    fixed = ev.evaluation_scenario(day, [PAPER_POLICY])
    chunk = ev.evaluation_scenario(day, [PAPER_POLICY] * ev.CHUNK)
    simulation.run(fixed, 0)  # warm the imports
    base = median_wall(lambda s: simulation.run(day, s), args.repeats)
    one = median_wall(lambda s: simulation.run(fixed, s), args.repeats)
    many = median_wall(lambda s: simulation.run(chunk, s), max(3, args.repeats // 2))
    load = _load_seconds()
    ev.robot_runs(fixed, 0, engine="kernel")  # loaded here too
    compiled = median_wall(lambda s: ev.robot_runs(fixed, s, engine="kernel"), args.repeats)
    print(f"lockdown house, 1 simulated day, medians of {args.repeats} runs")
    print(f"  three learners, shared mode (baseline)   {base * 1000:7.1f} ms")
    print(f"  fixed policy, no learner                 {one * 1000:7.1f} ms  ({one / base:.2f}x)")
    print(
        f"  evaluation task: {ev.CHUNK} policies, one seed  {many * 1000:7.1f} ms  "
        f"({many / ev.CHUNK * 1000:.1f} ms per robot-day)"
    )
    print(
        f"  fixed policy, compiled loop              {compiled * 1000:7.1f} ms  "
        f"({one / compiled:.0f}x faster than SimPy; loading it in a fresh process "
        f"{load:.2f} s)"
    )
    if args.oracle:
        with tempfile.TemporaryDirectory() as tmp:
            cmd = [
                sys.executable,
                "-m",
                "minisim",
                "oracle",
                str(SCENARIO),
                "--seeds",
                "4",
                "--duration",
                "1d",
                "--out",
                tmp,
                "--quiet",
            ]
            if args.workers:
                cmd += ["--workers", str(args.workers)]
            t0 = time.perf_counter()
            p = subprocess.run(cmd, capture_output=True, text=True, check=True)
            wall = time.perf_counter() - t0
        print(f"  minisim oracle, 4 seeds x 1 day          {wall:7.1f} s")
        print("   ", p.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    main()
