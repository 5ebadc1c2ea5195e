"""The command line: ``minisim run SCENARIO`` (argparse + rich).

Bad input (a scenario error, a bad option) is one clear message on stderr and exit status 2, with
nothing written. Ctrl-C (or SIGTERM) stops the run at the next slice of simulated time, writes the
summary with ``"interrupted": true`` and exits 130.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
from functools import partial
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table

from minisim.scenario import ScenarioError, load_scenario
from minisim.units import format_duration, parse_duration

EXIT_USAGE = 2
EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad input from the user: printed as one message, exit status 2."""


def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = -1
    if value < 0:
        raise argparse.ArgumentTypeError(f"expected a non-negative integer, got {text!r}")
    return value


def _duration(text: str) -> str:
    """Checked here for a clear option error; applied as the scenario override ``duration``."""
    try:
        value = parse_duration(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive duration, got {text!r}")
    return text


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="minisim", description="Simulate the social robot Mini living in a home."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run one scenario file")
    run.add_argument("scenario", type=Path, help="scenario file (TOML, see scenarios/README.md)")
    run.add_argument("--seed", type=_seed, default=0, help="non-negative integer (default 0)")
    run.add_argument(
        "--duration", type=_duration, help='simulated time, e.g. "1d", "12h" (default: scenario)'
    )
    run.add_argument(
        "--mode", choices=("shared", "twins"), help="comparison protocol, D-13 (default: scenario)"
    )
    run.add_argument(
        "--out",
        type=Path,
        help="trace path (default traces/<scenario>-seed<N>.mcap); the summary goes to "
        "PATH.summary.json",
    )
    run.add_argument("--no-trace", action="store_true", help="do not write the MCAP trace")
    run.add_argument("--quiet", action="store_true", help="no progress bar and no tables")
    rec = sub.add_parser(
        "recover", help="write a valid .mcap from the .part file a killed run left behind"
    )
    rec.add_argument("part", type=Path, help="the FILE.mcap.part to salvage")
    rec.add_argument("--out", type=Path, help="where to write (default: FILE.mcap)")
    ins = sub.add_parser("inspect", help="summarize a trace: time, topics, behaviours, policy")
    ins.add_argument("trace", type=Path, help="an .mcap trace written by minisim run")
    rep = sub.add_parser(
        "reproduce", help="check the paper's claims over many seeds and readings of the model"
    )
    rep.add_argument(
        "scenario",
        type=Path,
        nargs="?",
        default=Path("scenarios/lockdown-house.toml"),
        help="scenario file (default scenarios/lockdown-house.toml)",
    )
    rep.add_argument("--seeds", type=_positive, default=20, help="seeds 0..N-1 (default 20)")
    rep.add_argument("--out", type=Path, help="output folder (default reports/<scenario>/)")
    rep.add_argument("--workers", type=_positive, help="worker processes (default: all cores)")
    rep.add_argument(
        "--duration", type=_duration, help="simulated time per run (default: scenario)"
    )
    rep.add_argument(
        "--readings",
        nargs="+",
        metavar="READING",
        help="which readings to run (default all: " + ", ".join(_reading_names()) + ")",
    )
    return parser


def _reading_names() -> list[str]:
    from minisim.reproduce import READINGS

    return list(READINGS)


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


class _StopFlag:
    """Turns SIGINT/SIGTERM into a request the run checks between slices."""

    def __init__(self) -> None:
        self.requested = False
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        self.requested = True

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __call__(self) -> bool:
        return self.requested


def _write_json(path: Path, data: dict[str, Any]) -> None:
    """Write atomically: a reader never sees half a summary."""
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(data, indent=2) + "\n")
    os.replace(tmp, path)


def _policy_table(summary: dict[str, Any]) -> Table:
    learners = summary["learners"]
    table = Table(title="Greedy policy per state (✓: the paper's Fig. 7 action)")
    table.add_column("state", overflow="fold")
    table.add_column("paper", style="bold", overflow="fold")
    for lid in learners:
        table.add_column(lid, overflow="fold")
    for state, paper in summary["paper_policy"].items():
        cells = []
        for entry in learners.values():
            action = entry["policy"][state]
            cells.append("[green]✓[/]" if action == paper else f"[red]{action}[/]")
        table.add_row(state, paper, *cells)
    return table


def _learner_table(summary: dict[str, Any]) -> Table:
    twins = summary["mode"] == "twins"
    table = Table(title=f"Learners ({summary['mode']} mode)")
    for col in ("learner", "agreement", "real updates", "planning updates"):
        table.add_column(col, justify="right" if col != "learner" else "left")
    if twins:
        for col in ("actions", "failures", "wellbeing first", "wellbeing last"):
            table.add_column(col, justify="right")
    for lid, entry in summary["learners"].items():
        row = [
            lid,
            f"{entry['policy_agreement']}/16",
            str(entry["real_updates"]),
            str(entry["planning_updates"]),
        ]
        if twins:
            first, last = entry["wellbeing"].values()
            row += [str(entry["actions"]), str(entry["failures"]), _num(first), _num(last)]
        table.add_row(*row)
    return table


def _num(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def _report(console: Console, summary: dict[str, Any], summary_path: Path) -> None:
    console.print(_policy_table(summary))
    console.print(_learner_table(summary))
    (k1, first), (k2, last) = summary["wellbeing"].items()
    window = format_duration(round(summary["window_seconds"] * 1000))
    console.print(
        f"wellbeing: first {window} mean [bold]{_num(first)}[/], last {window} mean "
        f"[bold]{_num(last)}[/]; actions {summary['actions']}, failures {summary['failures']}; "
        f"{format_duration(round(summary['sim_seconds'] * 1000))} simulated in "
        f"{summary['wall_seconds']:.2f} s"
    )
    if summary["interrupted"]:
        console.print("[yellow]interrupted[/]: the summary holds the run up to that point")
    console.print(f"summary: {summary_path}")


def _cmd_run(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import simulation
    from minisim.summary import summarize

    try:
        overrides = {"duration": args.duration} if args.duration else None
        scenario = load_scenario(args.scenario, overrides)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{args.scenario}: cannot read the scenario: {exc.strerror}") from None
    trace = args.out or Path("traces") / f"{scenario.name}-seed{args.seed}.mcap"
    summary_path = trace.with_name(trace.name + ".summary.json")
    mode = args.mode or scenario.learning.mode
    writer = None
    if not args.no_trace:
        from minisim.trace.writer import TraceWriter

        try:
            writer = TraceWriter(trace, scenario, seed=args.seed, mode=mode)
        except OSError as exc:
            raise UsageError(f"{trace}: cannot write the trace: {exc.strerror}") from None
    ok = False
    try:
        sim = simulation.Simulation(
            scenario, args.seed, mode=mode, subscribers=[writer] if writer else []
        )
        with _StopFlag() as stop:
            run = sim.run if args.quiet else partial(_run_with_progress, sim, err=err)
            result = run(should_stop=stop)
        ok = True
    finally:
        # A crash still leaves a finished, readable file, kept as .part (not renamed).
        if writer is not None:
            trace_path = writer.close(success=ok)
    summary = summarize(result)
    _write_json(summary_path, summary)
    if not args.quiet:
        _report(console, summary, summary_path)
        if writer is not None:
            console.print(f"trace: {trace_path} ({writer.messages} messages)")
    return EXIT_INTERRUPTED if result.interrupted else 0


def _run_with_progress(sim: Any, should_stop: _StopFlag, err: Console) -> Any:
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[sim]}"),
        TimeElapsedColumn(),
    )
    total = sim.scenario.duration_ms
    with Progress(*columns, console=err, transient=True) as bar:
        task = bar.add_task(sim.scenario.name, total=total, sim="")

        def progress(done: int, total_ms: int) -> None:
            sim_time = f"{format_duration(done)} / {format_duration(total_ms)}"
            bar.update(task, completed=done, sim=sim_time)

        return sim.run(progress=progress, should_stop=should_stop)


def _cmd_recover(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.trace.recover import RecoverError, recover

    try:
        out, saved = recover(args.part, args.out)
    except RecoverError as exc:
        raise UsageError(str(exc)) from None
    console.print(f"recovered {saved} messages into {out}")
    return 0


def _cmd_inspect(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.trace.inspect import InspectError, inspect_trace, render

    try:
        info = inspect_trace(args.trace)
    except InspectError as exc:
        raise UsageError(str(exc)) from None
    render(info, console)
    return 0


def _cmd_reproduce(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import reproduce

    readings = args.readings or list(reproduce.READINGS)
    unknown = [r for r in readings if r not in reproduce.READINGS]
    if unknown:
        raise UsageError(
            f"unknown reading {unknown[0]!r}; expected one of {', '.join(reproduce.READINGS)}"
        )
    base = {"duration": args.duration} if args.duration else {}
    try:  # check the scenario (and every reading's overrides) before starting any worker
        scenario = load_scenario(args.scenario, base)
        for reading in readings:
            load_scenario(args.scenario, {**base, **reproduce.READINGS[reading]})
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or Path("reports") / scenario.name
    seeds = list(range(args.seeds))
    by_reading = {}
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=err, transient=True) as bar:
        task = bar.add_task(scenario.name, total=len(seeds) * len(readings))
        for reading in readings:
            bar.update(task, description=f"{scenario.name} · {reading}")
            by_reading[reading] = reproduce.run_seeds(
                args.scenario,
                {**base, **reproduce.READINGS[reading]},
                seeds,
                args.workers,
                done=lambda seed, summary: bar.advance(task),
            )
    table = reproduce.write_outputs(out, scenario.name, len(seeds), by_reading)
    held = sum(1 for r in table if r["holds"])
    console.print(
        f"{len(seeds)} seeds x {len(readings)} readings: {held}/{len(table)} claim rows hold; "
        f"report: {out / 'report.md'}, table: {out / 'claims.json'}"
    )
    return 0


_COMMANDS = {
    "run": _cmd_run,
    "recover": _cmd_recover,
    "inspect": _cmd_inspect,
    "reproduce": _cmd_reproduce,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``minisim`` console script; returns the exit status."""
    console, err = Console(), Console(stderr=True)
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return _COMMANDS[args.command](args, console, err)
    except UsageError as exc:
        err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
        return EXIT_USAGE


if __name__ == "__main__":
    sys.exit(main())
