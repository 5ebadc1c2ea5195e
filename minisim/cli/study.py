"""``minisim study FILE``: the robustness question in one command
(:mod:`minisim.studies.robustness`), with a progress bar, the headline table and the report."""

from __future__ import annotations

import argparse
import shlex
import sys
import time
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
    make_backend,
    os_message,
    progress_bar,
    write_failed,
)
from minisim.cli.stopping import StopFlag
from minisim.scenario import ScenarioError

#: Where a study writes when no --out is given: results/<study name>/.
DEFAULT_ROOT = Path("results")


def _command(args: argparse.Namespace, out: Path) -> str:
    words = ["minisim", "study", str(args.file), "--out", str(out)]
    if args.workers:
        words += ["--workers", str(args.workers)]
    if args.dask:
        words += ["--dask", args.dask]
    if args.plot:
        words.append("--plot")
    return shlex.join(words)


def cmd_study(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs
    from minisim.runner.backends import BackendLost
    from minisim.runner.policy_value import EvaluationFailed
    from minisim.runner.results import ResultsError, ResultsWriteError
    from minisim.studies.robustness import report
    from minisim.studies.robustness.file import load_study
    from minisim.studies.robustness.study import (
        Progress as StudyProgress,
    )
    from minisim.studies.robustness.study import (
        StudyFolderError,
        prepare,
        run_study,
        study_digest,
    )

    check_executor(args)
    try:
        study = load_study(args.file)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    for warning in study.warnings:  # runnable, but probably not what was meant
        print(f"{args.file}: warning: {warning}", file=sys.stderr)
    out = args.out or default_out(
        DEFAULT_ROOT / outputs.safe_component(study.name), args.file, study.name
    )
    backend = make_backend(args, 2, err)  # before the folder: an unreachable cluster writes nothing
    try:
        prepare(study, out)
    except (StudyFolderError, OSError) as exc:
        backend.close()
        if isinstance(exc, OSError):
            raise UsageError(f"--out {out}: cannot write there: {os_message(exc)}") from None
        raise UsageError(f"--out {exc}") from None
    started = time.perf_counter()
    counts = {"run": 0, "failed": 0, "reused": 0}
    with progress_bar(err, args.quiet, "{task.fields[units]}") as bar, StopFlag() as stop:
        stage: dict[str, Any] = {"id": None, "name": ""}

        def units_text() -> str:
            failed = f", {counts['failed']} failed" if counts["failed"] else ""
            # units a plan asked for that were made already (this folder, or earlier in this run)
            reused = (
                f", {counts['reused']:,} reused (from the folder, or made earlier in this run)"
                if counts["reused"]
                else ""
            )
            return f"· {counts['run']:,} units run{reused}{failed}"

        def on_stage(name: str, total: int, done: int) -> None:
            if stage["id"] is not None:
                bar.remove_task(stage["id"])
            stage["name"] = name
            stage["id"] = bar.add_task(name, total=total, completed=done, units=units_text())

        def on_unit(row: dict[str, Any]) -> None:
            counts["run"] += 1
            counts["failed"] += row.get("status") != "ok"
            advance = 1 if stage["name"] == "learning runs" else 0
            bar.update(stage["id"], advance=advance, units=units_text())

        def on_reused(n: int) -> None:
            counts["reused"] += n
            bar.update(stage["id"], units=units_text())

        def on_dropped(path: Path, n: int) -> None:
            err.print(
                f"[yellow]{escape(str(path))}: dropped a half-written last line[/] ({n} bytes)",
                highlight=False,
            )

        logged = not args.quiet and not err.is_terminal
        cells_done = [0]

        def on_cell(cell: Any, summary: dict[str, Any]) -> None:
            bar.update(stage["id"], advance=1, units=units_text())
            cells_done[0] += 1
            if logged:  # no bar in a log file: one line per cell instead
                err.print(
                    f"cell {cells_done[0]}/{len(study.cells)}: world {escape(cell.world)}, "
                    f"{escape(cell.label)}: oracle {summary['oracle']['value']:.1f} "
                    f"(so far: {time.perf_counter() - started:.0f} s, {units_text()[2:]})",
                    highlight=False,
                )

        def should_stop() -> bool:
            if stop.requested and stage["id"] is not None:
                bar.update(stage["id"], description="stopping (Ctrl-C again: abandon)")
            return stop.requested

        try:
            result = run_study(
                study,
                out,
                backend,
                should_stop=should_stop,
                should_abandon=lambda: stop.count >= 2,
                progress=StudyProgress(
                    on_stage=on_stage,
                    on_unit=on_unit,
                    on_cell=on_cell,
                    on_reused=on_reused,
                    on_dropped=on_dropped,
                ),
            )
        except ResultsError as exc:  # another study is writing the folder, say
            raise UsageError(str(exc)) from None
        except ResultsWriteError as exc:  # a full disk: the complete rows are kept
            write_failed(exc, err, "rerun the same command to continue from them")
            return EXIT_FAILED
        except (BackendLost, EvaluationFailed, RuntimeError, OSError) as exc:
            text = os_message(exc) if isinstance(exc, OSError) else str(exc)
            err.print(
                f"[bold red]error:[/] {escape(text)}; what finished is kept in "
                f"{escape(str(out))}: rerun the same command to continue",
                highlight=False,
            )
            return EXIT_FAILED
    if result is None:
        console.print(
            f"[yellow]stopped[/]: every finished unit is kept in {escape(str(out))}; rerun the "
            "same command to continue where it stopped"
        )
        return EXIT_INTERRUPTED
    digest = study_digest(study)
    command = _command(args, out)
    wall = time.perf_counter() - started
    try:
        report.write(out, study, result, command=command, digest=digest, wall_seconds=wall)
        figures: list[str] = []
        if args.plot:
            from minisim.studies.robustness import plot

            with err.status("figures"):
                figures = plot.draw(out)
            report.write(
                out,
                study,
                result,
                command=command,
                digest=digest,
                figures=figures,
                wall_seconds=wall,
            )
    except OSError as exc:
        err.print(f"[bold red]error:[/] {escape(os_message(exc))}", highlight=False)
        return EXIT_FAILED
    if not args.quiet:
        for world in study.worlds:
            console.print(headline_table(result["cells"], world.name, study))
    console.print(
        f"{len(study.cells)} cells, {study.seeds} learning households, "
        f"{counts['run']:,} unit{'' if counts['run'] == 1 else 's'} run now in {wall:.0f} s; "
        "report: "
        f"{escape(str(out / report.REPORT))}"
        + (f", {len(figures)} figures in {escape(str(out / 'figures'))}" if figures else "")
    )
    return 0


def headline_table(cells: list[dict[str, Any]], world: str, study: Any) -> Table:
    """The report's headline of one world for the terminal: per setting the oracle, and per
    learner its final regret [CI], time to ε and Δ against the reference [CI], stacked in one
    column each so the table fits a terminal."""
    from minisim.studies.robustness.report import ci, num, tte_text

    table = Table(
        title=f"world {escape(world)}: final regret [95 % CI] · time to ε (h) · Δ vs "
        f"{escape(study.reference)} [95 % CI]",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    table.add_column("perception")
    table.add_column("oracle", justify="right")
    for lid in study.learners:
        table.add_column(escape(lid), justify="right")
    for c in cells:
        if c["world"] != world:
            continue
        row = [", ".join(f"{k.rpartition('.')[2]}={v:g}" for k, v in c["settings"].items())]
        row.append(num(c["oracle"]["value"]))
        for lid in study.learners:
            e = c["learners"][lid]
            lines = [
                f"{num(e['final_regret'])} {ci(e['final_regret_ci'])}".strip(),
                f"t_ε {tte_text(e)}",
            ]
            if lid != study.reference:
                d = e["paired_vs_reference"]["final_regret"]
                lines.append(f"Δ {num(d['mean'])} {ci(d['ci'])}".strip())
            row.append("\n".join(lines))
        table.add_row(*map(escape, row), end_section=True)
    return table


def cmd_replot(folder: Path, console: Console, err: Console, quiet: bool) -> int:
    """``minisim plot STUDY_FOLDER``: draw a finished study's figures again."""
    from minisim.studies.robustness import plot

    try:
        with err.status("figures"):
            figures = plot.draw(folder)
    except plot.PlotError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        err.print(f"[bold red]error:[/] {escape(os_message(exc))}", highlight=False)
        return EXIT_FAILED
    if not quiet:
        console.print(f"{len(figures)} figures in {escape(str(folder / plot.FIGURES))}")
    return 0
