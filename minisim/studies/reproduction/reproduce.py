"""Checking the paper's claims (§VI) over many seeds and several readings of the model: the
entry point of ``minisim reproduce`` and of scripts.

A *reading* is a set of scenario overrides for a decision the paper leaves open (docs/model.md D-4,
D-9, D-13; :mod:`.readings`). Each reading runs the scenario for every seed (:mod:`.plan`), and
the runs' summaries and series become the outputs: ``claims.json`` (:mod:`.claims`),
``values.json`` (:mod:`.values`), the figures (:mod:`.figures`) and ``report.md``
(:mod:`.report`). The names those modules export stay importable from here.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs

from minisim.model.config import Scenario
from minisim.runner.figure_series import RunOutput
from minisim.studies.reproduction.claims import (
    CAUSES,
    CLAIM_IDS,
    PAPER_FIGURES,
    cause_of,
    claims,
    closeness,
    paper_interval,
    verdicts,
)
from minisim.studies.reproduction.plan import RUNS, ReadingTask, gather, plan
from minisim.studies.reproduction.readings import DEFAULT_READINGS, READINGS, slug
from minisim.studies.reproduction.report import (
    calibrated_markdown,
    ci_text,
    format_number,
    holds_text,
    measured_evidence,
    report_markdown,
    values_markdown,
)
from minisim.studies.reproduction.values import VALUES, policy_values, reading_scenarios

__all__ = [
    "CAUSES",
    "CLAIM_IDS",
    "DEFAULT_READINGS",
    "PAPER_FIGURES",
    "READINGS",
    "RUNS",
    "VALUES",
    "ReadingTask",
    "calibrated_markdown",
    "cause_of",
    "ci_text",
    "claims",
    "closeness",
    "draw_figures",
    "format_number",
    "gather",
    "holds_text",
    "measured_evidence",
    "paper_interval",
    "plan",
    "policy_values",
    "reading_scenarios",
    "report_markdown",
    "run_readings",
    "values_markdown",
    "verdicts",
    "write_outputs",
]


def run_readings(
    scenario_path: str | Path,
    readings: Mapping[str, Mapping[str, object]],
    seeds: Sequence[int],
    workers: int | None = None,
    done: Callable[[str, int, RunOutput], None] | None = None,
) -> dict[str, list[RunOutput]]:
    """Every reading's runs, in seed order, on a local process pool, kept in memory (for
    scripts and benchmarks; ``minisim reproduce`` uses a resumable results file)."""
    import tempfile

    from minisim.runner import backends as bk
    from minisim.runner import executor
    from minisim.runner import results as rf

    tasks = plan(scenario_path, readings, seeds)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / RUNS
        results = rf.ResultsFile.open(path, [t.key for t in tasks], resume=False)
        backend = bk.ProcessBackend(max(1, min(workers or bk.default_workers(), len(tasks))))
        by_key = {t.key: t for t in tasks}

        def on_row(row: Mapping[str, Any]) -> None:
            if done is not None and row.get("status") == "ok":
                task = by_key[row["run"]]
                done(task.reading, task.seed, RunOutput(row["summary"], row["series"]))

        try:
            executor.run_all(tasks, results, backend, on_row=on_row)
        finally:
            results.close()
        rows, _ = rf.read_rows(path)
    by_reading, failed = gather(rows, tasks, list(readings))
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed; first: {failed[0]['error']}")
    return by_reading


def write_outputs(
    out: Path,
    scenario_name: str,
    seeds: int,
    by_reading: Mapping[str, Sequence[RunOutput]],
    workers: int | None = None,
    scenarios: Mapping[str, Scenario] | None = None,
    oracles: Mapping[str, Sequence[int]] | None = None,
) -> list[dict[str, Any]]:
    """Every run's summary under ``out/runs/<reading>/``, ``claims.json``, the figures,
    ``values.json`` (:func:`policy_values`) and ``report.md`` (each written atomically).

    ``scenarios``: each reading's resolved scenario (``plan()``'s ``task.scenario``); without
    it, a reading's scenario is loaded again from its runs' summaries (the scenario file and
    the overrides they record), as :func:`plan` loaded it. ``oracles``: each reading's oracle
    policy (``minisim reproduce --oracle``), valued beside Fig. 7 and the learners."""
    from minisim.runner.outputs import write_json, write_text

    table: list[dict[str, Any]] = []
    for reading, outputs in by_reading.items():
        folder = out / "runs" / slug(reading)
        summaries = [o.summary for o in outputs]
        for summary in summaries:
            write_json(folder / f"seed{summary['seed']}.summary.json", summary)
        table += claims(summaries, reading)
    write_json(out / "claims.json", table)
    figures = draw_figures(out, scenario_name, by_reading, workers)
    proof = measured_evidence(by_reading)
    worlds = dict(scenarios) if scenarios is not None else reading_scenarios(by_reading)
    values = policy_values(by_reading, worlds, oracles=oracles)
    write_json(out / VALUES, values)
    sections = calibrated_markdown(table, by_reading, seeds)
    write_text(
        out / "report.md",
        report_markdown(scenario_name, seeds, table, figures, proof, values, sections),
    )
    return table


def draw_figures(
    out: Path,
    scenario_name: str,
    by_reading: Mapping[str, Sequence[RunOutput]],
    workers: int | None = None,
) -> dict[str, list[tuple[str, str]]]:
    """Every reading's figures, one reading per local worker of the shared executor (matplotlib
    is single-threaded and a reading's five figures take about two seconds). Drawn on this
    machine even when the runs ran on Dask: the files belong in ``out``."""
    from minisim.runner import backends as bk

    workers = min(workers or bk.default_workers(), len(by_reading))
    if workers <= 1:
        return {r: _figures(out, scenario_name, r, o) for r, o in by_reading.items()}
    backend = bk.ProcessBackend(workers)
    try:
        futures = {
            r: backend.submit("main", _FigureTask(out, scenario_name, r, list(o)))
            for r, o in by_reading.items()
        }
        return {r: f.result() for r, f in futures.items()}
    finally:
        backend.close()


@attrs.frozen
class _FigureTask:
    out: Path
    scenario_name: str
    reading: str
    outputs: list[RunOutput]

    def __call__(self) -> list[tuple[str, str]]:
        return _figures(self.out, self.scenario_name, self.reading, self.outputs)


def _figures(
    out: Path, scenario_name: str, reading: str, outputs: Sequence[RunOutput]
) -> list[tuple[str, str]]:
    """One reading's figures; (caption, file name), in the same order for every reading."""
    from minisim.studies.reproduction import figures

    tag = slug(reading)
    summaries = [o.summary for o in outputs]
    series = [o.series for o in outputs]
    seed = summaries[0]["seed"]
    where = f"{scenario_name}, {reading}"
    made = []

    def add(kind: str, caption: str, draw: Callable[[Path], object]) -> None:
        name = f"{kind}-{tag}.png"
        draw(out / name)
        made.append((caption, name))

    add(
        "fig5",
        f"Fig. 5, {reading}: MSE and steps to converge (95 % CI)",
        lambda p: figures.fig5(summaries, p, f"{where}: {len(summaries)} seeds"),
    )
    add(
        "fig6",
        f"Fig. 6, {reading}: Q(s, a*) per real execution, seed {seed} and spread",
        lambda p: figures.fig6(series, p, f"{where}: Q(s, a*), seed {seed}; band 10-90 %"),
    )
    add(
        "fig7",
        f"Fig. 7, {reading}: Dyna-Q+ final Q table, seed {seed}",
        lambda p: figures.fig7(
            summaries[0]["learners"]["dyna_q_plus"]["q_table"],
            p,
            f"Dyna-Q+ final Q table, {reading}, seed {seed}",
        ),
    )
    add(
        "fig8",
        f"Fig. 8, {reading}: wellbeing, first 300 min and last 5 min",
        lambda p: figures.fig8(series, p, f"{where}: wellbeing, seed {seed} and spread"),
    )
    add(
        "learning",
        f"{reading}: temperature and action frequencies over time",
        lambda p: figures.learning(series, p, f"{where}: exploration, seed {seed}"),
    )
    return made
