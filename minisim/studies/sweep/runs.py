"""Running a sweep: every (cell, seed) as a task of the shared executor
(:mod:`minisim.runner.executor`), each finished run appended at once to ``results.jsonl``.

A task holds the resolved scenario and the run seed, so workers need no scenario files and every
backend (process pool, Dask) gives the same rows; each runs through :func:`minisim.runner.execute`.
Retries, resume, exactly-once and stopping are the executor's (see there).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import attrs

from minisim.model.config import Scenario
from minisim.runner.backends import Backend
from minisim.runner.executor import Outcome, error_fields, run_all
from minisim.runner.results import ResultsFile
from minisim.studies.sweep.file import RunSpec, Sweep

RESULTS = "results.jsonl"

#: Learner figures copied from the run's summary into its row (the Q table and policy stay out:
#: they are most of a summary's size; ``--trace`` keeps whole summaries beside the traces).
_LEARNER_KEYS = (
    "kind",
    "policy_agreement",
    "wrong_states",
    "convergence_steps_mean",
    "mse_mean",
    "convergence_states",
    "real_updates",
    "planning_updates",
)


# --------------------------------------------------------------------------------------------
# The task a worker runs


@attrs.frozen
class RunTask:
    """Everything one run needs, sent to a worker (picklable, no file access needed)."""

    sweep: str
    key: str
    cell: int
    overrides: Mapping[str, Any]
    seed_index: int
    seed: int
    scenario: Scenario
    trace: str | None = None

    def identity(self) -> dict[str, Any]:
        return identity(self)

    def __call__(self) -> dict[str, Any]:
        return run_task(self)


#: The judgement of a learner's greedy policy on held-out households
#: (minisim.runner.policy_value.judge).
_JUDGED = ("greedy_value", "regret", "oracle_agreement", "tied_states")


def _wellbeing(windows: Mapping[str, float | None]) -> dict[str, float | None]:
    first, last = windows.values()
    return {"first": first, "last": last}


def _figures(summary: Mapping[str, Any]) -> dict[str, Any]:
    """The row's figures from a run's summary."""
    out: dict[str, Any] = {
        "mode": summary["mode"],
        "acting": summary.get("acting"),
        "sim_seconds": summary["sim_seconds"],
        "interrupted": summary["interrupted"],
        "actions": summary["actions"],
        "failures": summary["failures"],
        "outcomes": summary.get("outcomes"),
        "window_seconds": summary["window_seconds"],
        "wellbeing": _wellbeing(summary["wellbeing"]),
    }
    learners = {}
    for lid, entry in summary["learners"].items():
        figures = {k: entry[k] for k in _LEARNER_KEYS}
        for key in _JUDGED:  # present when the run judged its learners (docs: evaluate)
            if key in entry:
                figures[key] = entry[key]
        if "wellbeing" in entry:  # twins: the learner's own robot
            figures.update(
                actions=entry["actions"],
                failures=entry["failures"],
                outcomes=entry["outcomes"],
                wellbeing=_wellbeing(entry["wellbeing"]),
            )
        learners[lid] = figures
    out["learners"] = learners
    out["sim_wall_seconds"] = summary["wall_seconds"]
    return out


def identity(task: RunTask) -> dict[str, Any]:
    """The fields naming a run, first in its row."""
    return {
        "run": task.key,
        "sweep": task.sweep,
        "cell": task.cell,
        "overrides": dict(task.overrides),
        "seed_index": task.seed_index,
        "seed": task.seed,
    }


def run_task(task: RunTask) -> dict[str, Any]:
    """One run's row (in a worker). An exception of the run is part of the row, not raised."""
    from minisim import runner

    wall0, cpu0 = time.perf_counter(), time.process_time()
    row = identity(task)
    spec = runner.RunSpec(
        task.scenario,
        task.seed,
        overrides=task.overrides,
        trace=None if task.trace is None else Path(task.trace),
        force=True,  # the sweep's own folder: a rerun replaces its own traces
        # Rows hold no per-hour series: only a traced run's summary (minisim plot) needs them.
        hourly=task.trace is not None,
    )
    try:
        output = runner.execute(spec)
        if output.trace is not None:
            row["trace"] = task.trace
        row.update(status="ok", error=None, **_figures(output.summary))
    except Exception as exc:
        row.update(error_fields(exc))
    row["wall_seconds"] = time.perf_counter() - wall0
    # Below wall_seconds when the worker shared its core: how oversubscribed the machine was.
    row["cpu_seconds"] = time.process_time() - cpu0
    return row


# --------------------------------------------------------------------------------------------
# The plan


def tasks(sweep: Sweep, specs: Iterable[RunSpec], trace_dir: Path | None) -> list[RunTask]:
    """The tasks of ``specs`` (traces, if wanted, at ``trace_dir/<run key>.mcap``)."""
    return [
        RunTask(
            sweep=sweep.name,
            key=s.key,
            cell=s.cell.index,
            overrides=s.cell.overrides,
            seed_index=s.seed_index,
            seed=s.seed,
            scenario=s.cell.scenario,
            trace=None if trace_dir is None else str(trace_dir.resolve() / f"{s.key}.mcap"),
        )
        for s in specs
    ]


def run_sweep(
    sweep: Sweep,
    results: ResultsFile,
    backend: Backend,
    *,
    trace_dir: Path | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    should_abandon: Callable[[], bool] = lambda: False,
    on_row: Callable[[Mapping[str, Any]], None] | None = None,
    poll: float = 0.2,
) -> Outcome:
    """Run every planned run not already in ``results`` on ``backend``
    (:func:`minisim.runner.executor.run_all`)."""
    if trace_dir is not None:
        trace_dir.mkdir(parents=True, exist_ok=True)
    return run_all(
        tasks(sweep, sweep.runs(), trace_dir),
        results,
        backend,
        should_stop=should_stop,
        should_abandon=should_abandon,
        on_row=on_row,
        poll=poll,
    )
