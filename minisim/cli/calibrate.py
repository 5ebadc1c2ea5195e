"""``minisim calibrate CALIBRATION.toml``: fit open parameters to claims, validate on the rest."""

from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import Any

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from minisim.cli.common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    UsageError,
    check_executor,
    claim_outputs,
    default_out,
    evaluation_runner,
    write_failed,
)
from minisim.cli.stopping import StopFlag
from minisim.runner.executor import Stopped
from minisim.runner.results import ResultsWriteError

#: The files a calibration folder receives besides the evaluations (all written by minisim).
PRODUCTS = ("calibration.json", "report.md", "loss.png", "pareto.png", "calibrated.toml")


def cmd_calibrate(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs
    from minisim.studies.calibration.file import CalibrationError, load_calibration

    check_executor(args)
    try:
        cal = load_calibration(args.calibration)
    except CalibrationError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or default_out(
        Path("calibrations") / outputs.safe_component(cal.name), args.calibration, cal.name
    )
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder")
    inputs = [Path(args.calibration), *_scenario_files(cal)]
    scenario_out = args.scenario_out or out / "calibrated.toml"
    _check_folder(out, cal.name, scenario_out, args.force)
    _check_outputs(out, scenario_out, inputs, args.force)
    # One writer per output: a second calibration into the same folder is refused at its start.
    with claim_outputs([out / PRODUCTS[0], scenario_out]):
        return _calibrate(args, console, err, cal, out, scenario_out)


def _calibrate(
    args: argparse.Namespace,
    console: Console,
    err: Console,
    cal: Any,
    out: Path,
    scenario_out: Path,
) -> int:
    from minisim.runner import outputs
    from minisim.studies.calibration import fit as cb

    total = cal.budget * len(cal.seeds) + 2 * len(cal.validation_seeds)
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs (at most) · best loss {task.fields[best]}"),
        TimeElapsedColumn(),
    )
    with (
        StopFlag() as stop,
        # Not on a terminal (a log file, a pipe) the bar would leave only an empty line.
        Progress(
            *columns, console=err, transient=True, disable=args.quiet or not err.is_terminal
        ) as bar,
    ):
        task = bar.add_task(f"calibrate {cal.name}", total=total, best="–")
        made = [0]  # runs made now (the rest come from evaluations.jsonl)

        def on_row(_: Any) -> None:
            made[0] += 1
            bar.advance(task)

        run, backend, results = evaluation_runner(
            args, out / "evaluations.jsonl", err, stop, on_row=on_row
        )
        best = [float("inf")]

        def on_point(record: dict[str, Any]) -> None:
            best[0] = min(best[0], record["loss"])
            bar.update(task, best=f"{best[0]:.4g}")
            if args.verbose:
                shown = ", ".join(
                    f"{p.key}={p.text(record['values'][p.key])}" for p in cal.parameters
                )
                err.print(
                    f"point {record['index']} ({record['stage']}): {shown}: loss "
                    f"{record['loss']:.4g}",
                    highlight=False,
                )

        try:
            found = cb.calibrate(cal, run, on_point)
            bar.update(task, description="validating on fresh households")
            found["validation"] = cb.validate(cal, found["best"]["values"], run)
        except Stopped:
            console.print(
                "[yellow]stopped[/]: the runs so far are in "
                f"{escape(str(out / 'evaluations.jsonl'))}; run the same command again to "
                "continue"
            )
            return EXIT_INTERRUPTED
        except cb.RunFailed as exc:
            err.print(
                f"[bold red]error:[/] {escape(str(exc))}; the runs so far are in "
                f"{escape(str(out / 'evaluations.jsonl'))}",
                highlight=False,
            )
            return EXIT_FAILED
        except ResultsWriteError as exc:  # a full disk: the complete rows are kept
            write_failed(exc, err, "run the same command again to continue from them")
            return EXIT_FAILED
        finally:
            results.close()
            backend.close()
    found["validation_seeds"] = list(cal.validation_seeds)
    found["source"] = str(args.calibration)
    found["scenario"] = str(cal.scenario_path)
    found["fixed"] = {k: str(v) for k, v in cal.fixed.items()}
    from minisim.studies.calibration import report

    outputs.write_json(out / "calibration.json", found)
    outputs.write_text(scenario_out, report.scenario_text(cal, found, scenario_out))
    outputs.write_text(out / "report.md", report.markdown(cal, found))
    report.draw(cal, found, out / "loss.png", out / "pareto.png")
    if not args.quiet:
        console.print(_validation_table(cal, found))
    chosen = found["best"]
    used = len(found["points"]) * len(cal.seeds) + 2 * len(cal.validation_seeds)
    values = ", ".join(f"{p.key} = {p.text(chosen['values'][p.key])}" for p in cal.parameters)
    point = found["points"][chosen["index"]]
    console.print(
        f"fitted: {values} (loss {point['loss']:.3g}, {chosen['reason']}); "
        f"{len(found['points'])} points × {len(cal.seeds)} seeds; validated on "
        f"{len(cal.validation_seeds)} fresh households ({made[0]} runs made now, "
        f"{max(0, used - made[0])} from evaluations.jsonl); {escape(str(out))}/, "
        f"{escape(str(scenario_out))}",
        highlight=False,
    )
    return 0


def _scenario_files(cal: Any) -> list[Path]:
    from minisim.runner.run import input_files

    return [Path(p) for p in input_files(cal.base)]


def _check_folder(out: Path, name: str, scenario_out: Path, force: bool) -> None:
    """The folder holds this calibration or none (another's results would be replaced and its
    evaluations taken for this one's), and ``--scenario-out`` is none of its other files."""
    import json

    own = [out / n for n in (*PRODUCTS[:-1], "evaluations.jsonl")]
    if os.path.abspath(scenario_out) == os.path.abspath(out):  # a folder, made by the run
        raise UsageError(
            f"--scenario-out {scenario_out}: this is the --out folder; --scenario-out takes a "
            "file path (default: OUT/calibrated.toml)"
        )
    if any(os.path.abspath(scenario_out) == os.path.abspath(p) for p in own):
        raise UsageError(
            f"--scenario-out {scenario_out}: one of the calibration's own files in --out "
            f"({', '.join(p.name for p in own)}); choose another path"
        )
    try:
        held = json.loads((out / "calibration.json").read_text(encoding="utf-8")).get("name")
    except (OSError, ValueError, AttributeError):
        return  # none, or not minisim's: _check_outputs says so
    if held != name and not force:
        raise UsageError(
            f"--out {out}: holds calibration {held!r}, not {name!r}: its results would be "
            "replaced; choose another --out (or pass --force)"
        )


def _check_outputs(out: Path, scenario_out: Path, inputs: list[Path], force: bool) -> None:
    """The calibration folder's files may be replaced only if minisim wrote them (a
    ``calibration.json`` of minisim's says the folder is one)."""
    from minisim.runner import outputs

    try:
        outputs.check_output(
            out / "calibration.json", outputs.CALIBRATION, inputs=inputs, force=force
        )
        outputs.check_output(
            scenario_out, outputs.CALIBRATED, inputs=inputs, force=force, option="--scenario-out"
        )
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None
    ours = (out / "calibration.json").is_file()
    for name in PRODUCTS[1:]:
        path = out / name
        if path == scenario_out or not os.path.lexists(path):
            continue
        if not (ours or force):
            raise UsageError(
                f"{path}: exists in a folder without minisim's calibration.json; refusing to "
                "replace it (choose another --out, or pass --force)"
            )
        if not path.is_file():
            raise UsageError(f"{path}: not a regular file; choose another --out")


def _validation_table(cal: Any, found: dict[str, Any]) -> Table:
    table = Table(
        title=f"Validation on {len(cal.validation_seeds)} fresh households (* a target; ✓ holds)",
        box=box.SIMPLE_HEAD,
        pad_edge=False,
    )
    for col in ("claim", "paper", "fitted", "95 % CI", "base"):
        table.add_column(col, justify="left" if col == "claim" else "right", no_wrap=True)
    for row in found["validation"]:
        f, b = row["fitted"], row["base"]
        mark = "*" if row["role"] == "target" else ""
        table.add_row(
            escape(row["id"]) + mark,
            escape(str(row["paper"])),
            f"{_num(f['ours_mean'])} {_yes(f['holds'])}",
            _ci(f["ours_ci"]),
            f"{_num(b['ours_mean'])} {_yes(b['holds'])}",
        )
    return table


def _num(x: float | None) -> str:
    return "–" if x is None else f"{x:.3g}"


def _ci(ci: list[float | None]) -> str:
    low, high = ci
    return "" if low is None else f"[{low:.2g}, {high:.2g}]"


def _yes(holds: bool | None) -> str:
    return "–" if holds is None else "[green]✓[/]" if holds else "[red]✗[/]"
