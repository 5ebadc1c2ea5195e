"""Benchmark: households with routines at scale (issue 26) — a year of the family of four, and
what reading a calendar costs.

Prints, measured in this process (the simulation: ``Simulation(...).run()``, no trace, no
judging) and, for memory, in fresh processes (the whole ``minisim run --no-trace``):

- the 5-day lockdown run (median of 3), the baseline;
- a 365-day run of ``scenarios/family-of-four.toml`` (median of 2) and its ratio to the
  baseline (issue 26 asks for at most 80x: 73 times the simulated time);
- peak RSS of the family of four for 30 and 365 days (flat in the run's length);
- a calendar's expansion (``scenarios/shift-worker.toml``, the cache cleared; median of 5)
  against a two-week run of the same scenario (issue 26: at most 5 %).

    python benchmarks/bench_household.py [--skip-memory]
"""

from __future__ import annotations

import argparse
import datetime as dt
import statistics
import sys
import tempfile
import time
from pathlib import Path

import attrs

from minisim.household import calendar
from minisim.scenario import load_scenario
from minisim.sim.simulation import Simulation

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ROOT / "scenarios"
DAY_MS = 86_400_000


def run_seconds(scenario, seed: int = 0) -> float:
    t0 = time.perf_counter()
    Simulation(scenario, seed).run()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-memory", action="store_true")
    args = parser.parse_args()

    lockdown = load_scenario(SCENARIOS / "lockdown-house.toml")
    base = statistics.median(run_seconds(lockdown) for _ in range(3))
    print(f"lockdown house, 5 days          {base:8.2f} s (baseline)")

    family = load_scenario(SCENARIOS / "family-of-four.toml", {"duration": "365d"})
    year = statistics.median(run_seconds(family) for _ in range(2))
    print(f"family of four, 365 days        {year:8.2f} s  ({year / base:.0f}x the baseline)")

    if not args.skip_memory:
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_memory import peak_rss_mb

        with tempfile.TemporaryDirectory() as tmp:
            for days in (30, 365):
                rss, wall = peak_rss_mb(
                    SCENARIOS / "family-of-four.toml", days, "shared", Path(tmp)
                )
                print(f"family of four, {days:3d} days: peak RSS {rss:7.1f} MB ({wall:.1f} s)")

    shifts = load_scenario(SCENARIOS / "shift-worker.toml")
    person = next(p for p in shifts.people if p.calendar is not None)
    end = shifts.start + dt.timedelta(milliseconds=shifts.duration_ms)
    times = []
    for _ in range(5):
        calendar.expand.cache_clear()
        t0 = time.perf_counter()
        calendar.expand(person.calendar, shifts.start, end)
        times.append(time.perf_counter() - t0)
    expand = statistics.median(times)
    calendar.expand.cache_clear()
    two_weeks = statistics.median(
        run_seconds(attrs.evolve(shifts, duration_ms=14 * DAY_MS)) for _ in range(3)
    )
    print(
        f"calendar expansion (shift worker) {expand * 1000:6.1f} ms, "
        f"{expand / two_weeks:.1%} of a two-week run ({two_weeks:.2f} s)"
    )


if __name__ == "__main__":
    main()
