"""Sweeps for the sweep tests (test_sweep*.py): the small sweep, a file written, a sweep run
through the API on a process pool, its rows read back and compared without what depends on the
machine (wall times, attempts)."""

from __future__ import annotations

import json
from pathlib import Path

from conftest import LOCKDOWN

from minisim.runner import backends as bk
from minisim.runner import executor as ex
from minisim.runner import results as rf
from minisim.studies.sweep import runs as sw
from minisim.studies.sweep.file import load_sweep

#: Two cells x three seeds of a 6-hour twins run: about 0.1 s each.
SMALL = f"""
name = "small"
scenario = "{LOCKDOWN}"
seeds = 3
mode = "twins"

[set]
duration = "6h"

[grid]
"perception.user.miss_rate" = [0, 0.3]
"""


_UNSTABLE = ("wall_seconds", "sim_wall_seconds", "cpu_seconds", "attempts")


def _write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _flat(text: str) -> str:
    """Output as one line: rich wraps it at the terminal's width."""
    return " ".join(text.split())


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _comparable(rows: list[dict]) -> list[dict]:
    """The rows by run key, without what depends on the machine (wall times, attempts)."""
    out = [{k: v for k, v in row.items() if k not in _UNSTABLE} for row in rows]
    return sorted(out, key=lambda r: r["run"])


def _run_api(sweep_path: Path | sw.Sweep, out: Path, workers: int) -> ex.Outcome:
    sweep = sweep_path if isinstance(sweep_path, sw.Sweep) else load_sweep(sweep_path)
    results = rf.ResultsFile.open(out / sw.RESULTS, [r.key for r in sweep.runs()], resume=False)
    try:
        return sw.run_sweep(sweep, results, bk.ProcessBackend(workers))
    finally:
        results.close()
