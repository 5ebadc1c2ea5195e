"""Benchmark: a robustness study (``minisim study``), first run and rerun from its cache.

Prints, measured in this process on the process pool (``--workers``, default all cores):

- a bare SimPy clock ticking every 0.2 s for one simulated day (the baseline every figure
  is also given against, so a slow machine reads as a slow machine);
- the study's first run (no user cache): its wall time, the learning runs' share, and per cell
  the oracle's time (cold: a world's first cell; warm: later cells) and the checkpoint values';
- the same learning runs without checkpoints (the same tasks on a fresh pool of the same
  executor, checkpoints only at t = 0 and the end): the cost the checkpoints add is
  (learning + checkpoint values) / plain runs;
- a rerun in the same folder: everything from the cache (should be a small fraction).

    python benchmarks/bench_study.py [--study studies/perception-robustness-quick.toml]
        [--workers N]
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import simpy

from minisim.runner.backends import ProcessBackend, default_workers
from minisim.runner.executor import run_all
from minisim.runner.results import ResultsFile
from minisim.studies.robustness.file import load_study
from minisim.studies.robustness.households import Households
from minisim.studies.robustness.study import learning_tasks, prepare, run_study

ROOT = Path(__file__).resolve().parent.parent
QUICK = ROOT / "studies" / "perception-robustness-quick.toml"


def bare_clock(duration_ms: int = 86_400_000, tick_ms: int = 200) -> float:
    env = simpy.Environment()

    def ticks():
        while True:
            yield env.timeout(tick_ms)

    env.process(ticks())
    t0 = time.perf_counter()
    env.run(until=duration_ms)
    return time.perf_counter() - t0


class _Nothing:
    """A task that does nothing (to start the pool's fork server)."""

    key = "nothing"

    def identity(self) -> dict:
        return {"run": self.key}

    def __call__(self) -> dict:
        return {"run": self.key, "status": "ok"}


def plain_runs(study, workers: int) -> float:
    """The study's learning runs without checkpoints (only t = 0 and the end), as the study
    runs them: the same tasks on a fresh pool of the same executor (its fork server, its
    results file), so that the ratio below counts what the checkpoints add, not the pool."""
    import attrs

    households = Households.of(study.seed, study.seeds, study.search_households, study.households)
    end = max(cell.scenario.duration_ms for cell in study.cells)
    tasks = [attrs.evolve(t, checkpoint_ms=end) for t in learning_tasks(study, households)]
    with tempfile.TemporaryDirectory() as tmp:
        results = ResultsFile.open(Path(tmp) / "plain.jsonl", None, resume=False)
        try:
            t0 = time.perf_counter()
            run_all(tasks, results, ProcessBackend(workers))
            return time.perf_counter() - t0
        finally:
            results.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--study", type=Path, default=QUICK)
    parser.add_argument("--workers", type=int, default=None)
    args = parser.parse_args()
    os.environ["MINISIM_CACHE"] = "off"
    workers = args.workers or default_workers()
    study = load_study(args.study)
    clock = statistics.median(bare_clock() for _ in range(5))
    print(f"{study.name}: {len(study.cells)} cells, {study.seeds} seeds, {workers} workers")
    print(f"  bare SimPy clock, 1 simulated day     {clock:8.3f} s (baseline)")
    # The pools' fork server (and what it preloads: minisim, the compiled loop) started once
    # before anything is timed, as it is for every stage after a command's first.
    warm = ProcessBackend(workers)
    warm.submit("main", _Nothing()).result()
    warm.close()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "out"
        prepare(study, out)
        t0 = time.perf_counter()
        result = run_study(study, out, ProcessBackend(workers))
        first = time.perf_counter() - t0
        t0 = time.perf_counter()
        run_study(study, out, ProcessBackend(workers))
        again = time.perf_counter() - t0
    timings = result["timings"]
    print(f"  first run                             {first:8.1f} s  ({first / clock:,.0f}x)")
    print(f"    learning runs with checkpoints      {timings['learning_s']:8.1f} s")
    firsts = {c.world: c.index for c in reversed(study.cells)}
    cold = [t["oracle_s"] for t in timings["cells"] if firsts[t["world"]] == t["cell"]]
    warm = [t["oracle_s"] for t in timings["cells"] if firsts[t["world"]] != t["cell"]]
    values = sum(t["values_s"] for t in timings["cells"])
    print(f"    oracle per cell, cold (median)      {statistics.median(cold):8.1f} s")
    if warm:
        print(f"    oracle per cell, warm (median)      {statistics.median(warm):8.1f} s")
    print(f"    checkpoint and baseline values      {values:8.1f} s")
    plain = plain_runs(study, workers)
    print(f"  the same runs, no checkpoints         {plain:8.1f} s")
    print(
        f"  runs + checkpoint values / plain runs {(timings['learning_s'] + values) / plain:8.2f}x"
    )
    print(f"  rerun from the cache                  {again:8.1f} s  ({again / first:.1%} of first)")


if __name__ == "__main__":
    main()
