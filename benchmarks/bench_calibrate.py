"""Benchmark: ``minisim calibrate`` on the lockdown house (two parameters), and its speed-up.

1. The speed-up: the design stage alone of the shipped calibration (``--points`` Sobol points x
   its 10 households, no refinement, no validation) with 1 worker and with N workers, medians of
   ``--repeats`` runs each, in one process; the ratio is the speed-up (linear would be N).
2. ``--full``: the whole shipped calibration (scenarios/calibrations/lockdown-fig8.toml: 48 points
   x 10 households, then 2 x 20 validation runs) once, with N workers: the figure the
   calibration issue asks for (within 15 min on a 2-core machine).
3. ``--wide``: the six-parameter TPE fit (lockdown-fig8-wide.toml: 200 points x 6 households
   and 2 x 20 validation runs) once, then the same again on its results file: the time of a
   fit (issue 29: within 30 min on 2 cores) and of its resumption, and the runs the second
   pass ran (0: a resumed fit runs no finished point again).

    python benchmarks/bench_calibrate.py [--workers 2] [--points 4] [--repeats 3] [--full] [--wide]
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import attrs

from minisim.runner import backends as bk
from minisim.runner import executor as ex
from minisim.runner import results as rf
from minisim.studies.calibration import fit as cb
from minisim.studies.calibration.file import load_calibration

ROOT = Path(__file__).resolve().parent.parent
FILE = ROOT / "scenarios/calibrations/lockdown-fig8.toml"
WIDE = ROOT / "scenarios/calibrations/lockdown-fig8-wide.toml"


def runner(workers: int, folder: Path):
    """``run(tasks) -> rows`` on a fresh process pool and results file (no cache between runs)."""
    backend = bk.ProcessBackend(workers)
    results = rf.ResultsFile.open(folder / "evaluations.jsonl", None, resume=True)

    def run(tasks):
        ex.run_all(tasks, results, backend, keep_open=True)
        keys = {t.key for t in tasks}
        return [r for r in results.rows if r["run"] in keys]

    return run, backend, results


def design_only(workers: int, points: int) -> float:
    cal = attrs.evolve(load_calibration(FILE), initial=points, budget=points)
    with tempfile.TemporaryDirectory() as tmp:
        run, backend, results = runner(workers, Path(tmp))
        try:
            t0 = time.perf_counter()
            search = cb.Search(cal, run)
            search.evaluate(search.design(), "design")
            return time.perf_counter() - t0
        finally:
            results.close()
            backend.close()


def full(workers: int, file: Path = FILE, folder: Path | None = None) -> tuple[float, dict]:
    cal = load_calibration(file)
    with tempfile.TemporaryDirectory() as tmp:
        run, backend, results = runner(workers, folder or Path(tmp))
        try:
            t0 = time.perf_counter()
            found = cb.calibrate(cal, run)
            found["validation"] = cb.validate(cal, found["best"]["values"], run)
            return time.perf_counter() - t0, found
        finally:
            results.close()
            backend.close()


def wide(workers: int) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        first, found = full(workers, WIDE, folder)
        lines = len((folder / "evaluations.jsonl").read_text().splitlines())
        again, replayed = full(workers, WIDE, folder)
        more = len((folder / "evaluations.jsonl").read_text().splitlines()) - lines
        assert replayed["points"] == found["points"]
        print(
            f"wide calibration ({len(found['points'])} points, {lines} runs), {workers} workers: "
            f"{first / 60:.1f} min; again from its results file: {again:.1f} s, {more} runs"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--workers", type=int, default=bk.default_workers())
    parser.add_argument("--points", type=int, default=4)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--full", action="store_true")
    parser.add_argument("--wide", action="store_true", help="only the six-parameter TPE fit")
    args = parser.parse_args()
    if args.wide:
        wide(args.workers)
        return
    cal = load_calibration(FILE)
    runs = args.points * len(cal.seeds)
    times = {}
    for workers in sorted({1, args.workers}):
        samples = [design_only(workers, args.points) for _ in range(args.repeats)]
        times[workers] = statistics.median(samples)
        print(
            f"design of {args.points} points x {len(cal.seeds)} households ({runs} runs of 5 "
            f"days), {workers} worker(s): median {times[workers]:.1f} s of {args.repeats} "
            f"({times[workers] / runs:.2f} s per run)"
        )
    if args.workers > 1:
        print(
            f"speed-up with {args.workers} workers: {times[1] / times[args.workers]:.2f}x "
            f"(linear: {args.workers}x)"
        )
    if args.full:
        seconds, found = full(args.workers)
        best = found["best"]["values"]
        print(
            f"full calibration ({len(found['points'])} points x {len(cal.seeds)} households + "
            f"{2 * len(cal.validation_seeds)} validation runs), {args.workers} workers: "
            f"{seconds / 60:.1f} min; fitted {best}"
        )


if __name__ == "__main__":
    main()
