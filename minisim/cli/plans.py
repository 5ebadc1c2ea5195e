"""``minisim reproduce`` and ``sweep``: plans of many runs on the shared executor."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from minisim.cli.common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    UsageError,
    check_executor,
    default_out,
    evaluation_runner,
    load_checked,
    option_overrides,
    run_plan,
)
from minisim.cli.stopping import StopFlag
from minisim.runner.executor import Stopped
from minisim.scenario import ScenarioError
from minisim.studies.reproduction.readings import DEFAULT_READINGS, READINGS


def _report_folder(out: Path, force: bool) -> None:
    """``out`` may hold a reproduction: a new or empty folder, or one minisim wrote."""
    from minisim.studies.reproduction import reproduce

    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        own = (out / reproduce.RUNS).exists() or (out / "claims.json").exists()
        if not own:
            raise UsageError(
                f"--out {out}: a folder that holds files minisim reproduce did not write; "
                "choose another --out"
            )


def cmd_reproduce(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs
    from minisim.studies.reproduction import reproduce

    check_executor(args)
    bundled = Path(__file__).resolve().parents[2] / "scenarios" / "lockdown-house.toml"
    if args.scenario == Path("scenarios/lockdown-house.toml") and not args.scenario.exists():
        args.scenario = bundled  # the default from outside the repository: the bundled house
    readings = args.readings or list(DEFAULT_READINGS)
    unknown = [r for r in readings if r not in READINGS]
    if unknown:
        raise UsageError(f"unknown reading {unknown[0]!r}; expected one of {', '.join(READINGS)}")
    twice = sorted({r for r in readings if readings.count(r) > 1})
    if twice:
        raise UsageError(f"--readings: {', '.join(map(repr, twice))} listed twice; give each once")
    base = option_overrides(args)
    scenario = load_checked(args.scenario, base)
    overrides = {r: {**base, **READINGS[r]} for r in readings}
    try:  # every reading's overrides are checked before any worker starts
        tasks = reproduce.plan(args.scenario, overrides, list(range(args.seeds)))
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or default_out(
        Path("reports") / outputs.safe_component(scenario.name), args.scenario, scenario.name
    )
    _report_folder(out, force=False)
    path = out / reproduce.RUNS
    keys = [t.key for t in tasks]
    outcome, rows = run_plan(
        args, f"{escape(scenario.name)} · {len(readings)} readings", tasks, path, err
    )
    if outcome is None:
        return EXIT_FAILED
    if outcome.interrupted:
        have = outcome.already + outcome.ran
        console.print(
            f"[yellow]stopped[/]: {have} of {len(keys)} runs are in {escape(str(path))}; "
            "continue with --resume"
        )
        return EXIT_INTERRUPTED
    by_reading, failed = reproduce.gather(rows, tasks, readings)
    if failed:
        err.print(
            f"[bold red]error:[/] {len(failed)} runs failed (first: "
            f"{escape(str(failed[0].get('error')))}); see {escape(str(path))}",
            highlight=False,
        )
        return EXIT_FAILED
    from minisim.runner.policy_value import EvaluationFailed

    try:
        oracles = None
        if args.oracle:
            oracles = _reading_oracles(args, tasks, readings, out, console, err)
        if args.oracle and oracles is None:
            return EXIT_INTERRUPTED
        with err.status("report and figures"):
            table = reproduce.write_outputs(
                out,
                scenario.name,
                args.seeds,
                by_reading,
                args.workers if not args.dask else None,
                scenarios={t.reading: t.scenario for t in tasks},
                oracles=oracles,
            )
    except EvaluationFailed as exc:
        err.print(
            f"[bold red]error:[/] {escape(str(exc))}; the runs are kept in {escape(str(path))}: "
            "rerun with --resume",
            highlight=False,
        )
        return EXIT_FAILED
    if not args.quiet:
        console.print(_claims_table(table, readings[0]))
    held = sum(1 for r in table if r["holds"])
    console.print(
        f"{args.seeds} seeds x {len(readings)} readings: {held}/{len(table)} claim rows hold "
        f"({outcome.ran} runs now, {outcome.already} already there, {outcome.retried} "
        f"retried); report: {escape(str(out / 'report.md'))}"
    )
    return 0


def _reading_oracles(
    args: argparse.Namespace,
    tasks: list[Any],
    readings: list[str],
    out: Path,
    console: Console,
    err: Console,
) -> dict[str, tuple[int, ...]] | None:
    """Each reading's oracle policy (one search per distinct world), or None when stopped."""
    import attrs

    from minisim.model.config import DAY
    from minisim.runner import outputs
    from minisim.runner.keys import world_digest
    from minisim.studies import oracle
    from minisim.studies.reproduction.readings import slug

    found: dict[str, tuple[int, ...]] = {}
    by_world: dict[str, tuple[int, ...]] = {}
    with StopFlag() as stop:
        run, backend, results = evaluation_runner(args, out / "oracle-evaluations.jsonl", err, stop)
        try:
            for reading in readings:
                scenario = next(t.scenario for t in tasks if t.reading == reading)
                digest = world_digest(scenario)
                if digest not in by_world:
                    world = attrs.evolve(scenario, duration_ms=min(scenario.duration_ms, DAY))
                    with err.status(f"oracle of {escape(reading)}"):
                        result = oracle.search(world, range(4), range(4, 8), run)
                    outputs.write_json(out / f"oracle-{slug(reading)}.json", result)
                    by_world[digest] = tuple(result["policy_indices"])
                found[reading] = by_world[digest]
        except Stopped:
            console.print(
                "[yellow]stopped[/] while searching the oracles: the same command with --resume "
                "continues"
            )
            return None
        finally:
            results.close()
            backend.close()
    return found


def _claims_table(table: list[dict[str, Any]], reading: str) -> Table:
    from minisim.studies.reproduction.report import ci_text, format_number, holds_text

    out = Table(title=f"Claims under the {escape(reading)!s} reading", box=box.SIMPLE_HEAD)
    for col in ("claim", "paper", "ours", "95 % CI", "holds"):
        out.add_column(col, justify="left" if col == "claim" else "right")
    for row in table:
        if row["reading"] != reading:
            continue
        out.add_row(
            escape(row["claim"]),
            format_number(row["paper"]),
            format_number(row["ours_mean"]),
            ci_text(row),
            holds_text(row),
        )
    return out


def cmd_sweep(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.studies.sweep import runs as sw
    from minisim.studies.sweep.file import load_sweep

    check_executor(args)
    try:
        sweep = load_sweep(args.file)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    from minisim.runner import outputs

    out = args.out or default_out(
        Path("sweeps") / outputs.safe_component(sweep.name), args.file, sweep.name
    )
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder (a sweep writes a folder of results)")
    path = out / sw.RESULTS
    if args.plot:  # the figures' files: refused before the runs if they are not minisim's
        from minisim.studies.sweep.plot import planned_outputs

        try:
            for figure in planned_outputs(sweep, out):
                kind = outputs.SWEEP_NUMBERS if figure.suffix == ".json" else outputs.PLOT
                outputs.check_output(figure, kind, force=args.force)
        except outputs.OutputError as exc:
            raise UsageError(str(exc)) from None
    trace_dir = path.parent / "traces" if args.trace else None
    tasks = sw.tasks(sweep, sweep.runs(), trace_dir)
    outcome, rows = run_plan(args, escape(sweep.name), tasks, path, err)
    if outcome is None:
        return EXIT_FAILED
    have = outcome.already + outcome.ran
    if outcome.interrupted:
        console.print(
            f"[yellow]stopped[/]: {have} of {outcome.planned} runs are in {escape(str(path))}"
            + (f" ({outcome.abandoned} in progress abandoned)" if outcome.abandoned else "")
            + "; continue with --resume"
        )
        return EXIT_INTERRUPTED
    errors = sum(r["status"] != "ok" for r in rows)
    console.print(
        f"{outcome.planned} runs in {escape(str(path))} ({outcome.ran} new, "
        f"{outcome.already} already there; {outcome.retried} retried after their worker died)"
        + (f'; [red]{errors} failed[/] (see their "error")' if errors else "")
    )
    if rows and errors == len(rows):  # nothing to tabulate or draw: the sweep failed
        first = next(r for r in rows if r["status"] != "ok")
        err.print(
            f"[bold red]error:[/] every run failed (first: {escape(str(first.get('error')))}); "
            f"see {escape(str(path))}",
            highlight=False,
        )
        return EXIT_FAILED
    from minisim.studies.sweep import (
        plot as sweep_plot,  # scipy and matplotlib: only once the runs are done
    )

    curves = sweep_plot.robustness(sweep, rows)
    if not args.quiet:
        for table in sweep_plot.tables(sweep, curves):
            console.print(table)
    if args.plot:
        for png in sweep_plot.plot(sweep, curves, out):
            console.print(f"plot: {escape(str(png))}")
    return 0
