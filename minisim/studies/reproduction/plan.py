"""The reproduction's runs: one task per (reading, seed) for the shared executor, and the
finished runs gathered back from the results file's rows.

A module of its own so that a worker unpickling a task imports the runner and this, not the
claims or the report.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs

from minisim.model.config import Scenario
from minisim.runner.figure_series import RunOutput
from minisim.studies.reproduction.readings import slug

#: The results file of ``minisim reproduce`` in its output folder (resumable, one row a run).
RUNS = "runs.jsonl"


@attrs.frozen
class ReadingTask:
    """One (reading, seed) run of the reproduction, as a task of the shared executor: its row
    carries the run's summary and figure series (:mod:`minisim.runner.figure_series`)."""

    key: str
    reading: str
    seed: int
    scenario: Scenario
    overrides: Mapping[str, object]

    def identity(self) -> dict[str, Any]:
        return {"run": self.key, "reading": self.reading, "seed": self.seed}

    def __call__(self) -> dict[str, Any]:
        from minisim import runner

        spec = runner.RunSpec(self.scenario, self.seed, overrides=self.overrides, series=True)
        return runner.execute_row(
            self.identity(), spec, lambda o: {"summary": o.summary, "series": o.series}
        )


def plan(
    scenario_path: str | Path,
    readings: Mapping[str, Mapping[str, object]],
    seeds: Sequence[int],
) -> list[ReadingTask]:
    """Every (reading, seed) task, the twins readings first (several robots per run: the longest
    jobs, started early so both cores stay busy to the end). Raises ScenarioError on a reading
    whose overrides the scenario rejects; a task's key is the digest of what it runs, so a
    resume recognises a run by its scenario and seed, and refuses a changed scenario."""
    from minisim.runner.keys import run_key
    from minisim.scenario import load_scenario

    tasks = []
    for reading, overrides in readings.items():
        scenario = load_scenario(scenario_path, dict(overrides))
        for seed in seeds:
            key = f"{slug(reading)}/seed{seed}/{run_key(scenario, seed)}"
            tasks.append(ReadingTask(key, reading, seed, scenario, dict(overrides)))
    tasks.sort(key=lambda t: t.scenario.learning.mode != "twins")
    return tasks


def gather(
    rows: Iterable[Mapping[str, Any]], tasks: Sequence[ReadingTask], readings: Sequence[str]
) -> tuple[dict[str, list[RunOutput]], list[Mapping[str, Any]]]:
    """The finished runs of ``tasks`` per reading (in the order of ``readings``), in seed
    order, and the rows that failed."""
    by_key = {row["run"]: row for row in rows}
    by_reading: dict[str, list[RunOutput]] = {}
    failed = []
    for task in sorted(tasks, key=lambda t: t.seed):
        row = by_key.get(task.key)
        if row is None:
            continue
        if row.get("status") != "ok":
            failed.append(row)
            continue
        by_reading.setdefault(task.reading, []).append(RunOutput(row["summary"], row["series"]))
    return {r: by_reading[r] for r in readings if r in by_reading}, failed
