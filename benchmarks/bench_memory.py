"""Benchmark: peak memory (RSS) of ``minisim run --no-trace`` against the run's length.

Each length runs in a fresh process (the real command line, judging included), and its peak
resident set size is read from the kernel's accounting of that one child (``os.wait4``'s
``ru_maxrss``). Issue 14 asks for a 200-day run within 30 % of a 20-day run.

    python benchmarks/bench_memory.py [--days 20 200] [--mode shared] [--scenario PATH]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def peak_rss_mb(scenario: Path, days: float, mode: str, out_dir: Path) -> tuple[float, float]:
    """(peak RSS in MB, wall seconds) of one ``minisim run`` of ``days`` simulated days."""
    cmd = [
        sys.executable,
        "-m",
        "minisim",
        "run",
        str(scenario),
        "--duration",
        f"{days:g}d",
        "--mode",
        mode,
        "--no-trace",
        "--quiet",
        "--force",
        "--out",
        str(out_dir / f"bench-{days:g}d.mcap"),
    ]
    t0 = time.perf_counter()
    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - t0
    if child.returncode != 0:
        raise SystemExit(f"{' '.join(cmd)} exited with {child.returncode}")
    return usage.ru_maxrss / 1024, wall  # Linux reports kilobytes


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--days", type=float, nargs="+", default=[20, 200])
    parser.add_argument("--mode", choices=("shared", "twins"), default="shared")
    args = parser.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for days in args.days:
            rss, wall = peak_rss_mb(args.scenario, days, args.mode, Path(tmp))
            rows.append((days, rss))
            print(f"{days:>7g} days  peak RSS {rss:7.1f} MB  ({wall:.1f} s)", flush=True)
    base_days, base = rows[0]
    for days, rss in rows[1:]:
        print(f"{days:g} days / {base_days:g} days: {rss / base:.2f}x (issue 14: at most 1.30x)")


if __name__ == "__main__":
    main()
