"""The command line: ``minisim run SCENARIO``, ``sweep FILE`` and the rest (argparse + rich).

Bad input (a scenario error, a bad option) is one clear message on stderr and exit status 2, with
nothing written. Ctrl-C (or SIGTERM) stops the run at the next slice of simulated time, writes the
summary with ``"interrupted": true`` and exits 130; a sweep stops after the runs in progress (a
second Ctrl-C abandons them), keeps every row written and exits 130, resumable.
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
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)
from rich.table import Table

from minisim.readings import DEFAULT_READINGS, READINGS
from minisim.scenario import ScenarioError, load_scenario
from minisim.units import format_duration, parse_duration

EXIT_FAILED = 1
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
        help="which readings to run (default: "
        + ", ".join(DEFAULT_READINGS)
        + "; also: "
        + ", ".join(r for r in READINGS if r not in DEFAULT_READINGS)
        + ")",
    )
    swp = sub.add_parser(
        "sweep",
        help="run a sweep file: a grid of overrides x seeds, on local processes or Dask",
        description="Run every cell of a sweep file (scenarios/sweeps/README.md) for every seed, "
        "appending each run to DIR/results.jsonl as it ends.",
    )
    swp.add_argument("file", type=Path, help="sweep file (TOML, see scenarios/sweeps/README.md)")
    swp.add_argument(
        "--workers",
        type=_positive,
        help="worker processes, local or of --dask local (default: all cores)",
    )
    swp.add_argument(
        "--dask",
        metavar="local|ADDRESS",
        help='run on Dask: "local" starts a LocalCluster on this machine, tcp://host:8786 '
        "uses a running scheduler",
    )
    swp.add_argument("--out", type=Path, help="output folder (default sweeps/<sweep name>/)")
    swp.add_argument(
        "--resume", action="store_true", help="continue DIR/results.jsonl: skip the runs there"
    )
    swp.add_argument(
        "--trace", action="store_true", help="keep each run's MCAP trace and summary in DIR/traces/"
    )
    swp.add_argument(
        "--plot",
        action="store_true",
        help="draw the robustness curves (DIR/robustness-*.png) once every run is in",
    )
    swp.add_argument("--quiet", action="store_true", help="no progress bar and no tables")
    return parser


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
        self.count = 0  # how many requests: a sweep abandons its runs in flight on the second
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> _StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        self.requested = True
        self.count += 1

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

    readings = args.readings or list(DEFAULT_READINGS)
    unknown = [r for r in readings if r not in READINGS]
    if unknown:
        raise UsageError(f"unknown reading {unknown[0]!r}; expected one of {', '.join(READINGS)}")
    base = {"duration": args.duration} if args.duration else {}
    overrides = {r: {**base, **READINGS[r]} for r in readings}
    try:  # check the scenario (and every reading's overrides) before starting any worker
        scenario = load_scenario(args.scenario, base)
        for reading in readings:
            load_scenario(args.scenario, overrides[reading])
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or Path("reports") / scenario.name
    seeds = list(range(args.seeds))
    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} runs"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=err, transient=True) as bar:
        task = bar.add_task(
            f"{scenario.name} · {len(readings)} readings", total=len(seeds) * len(readings)
        )
        by_reading = reproduce.run_readings(
            args.scenario,
            overrides,
            seeds,
            args.workers,
            done=lambda reading, seed, output: bar.advance(task),
        )
        bar.update(task, description=f"{scenario.name} · report and figures")
        table = reproduce.write_outputs(out, scenario.name, len(seeds), by_reading, args.workers)
    held = sum(1 for r in table if r["holds"])
    console.print(
        f"{len(seeds)} seeds x {len(readings)} readings: {held}/{len(table)} claim rows hold; "
        f"report: {out / 'report.md'}, table: {out / 'claims.json'}"
    )
    return 0


def _cmd_sweep(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import sweep as sw
    from minisim.sweep_file import load_sweep

    if args.dask not in (None, "local") and args.workers is not None:
        raise UsageError("--workers sets local workers; a running Dask cluster has its own")
    if args.dask not in (None, "local") and "://" not in args.dask:
        raise UsageError(
            f'--dask: expected "local" or a scheduler address such as '
            f"tcp://host:8786, got {args.dask!r}"
        )
    try:
        sweep = load_sweep(args.file)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or Path("sweeps") / sweep.name
    planned = sweep.runs()
    path = out / sw.RESULTS
    keys = [r.key for r in planned]
    try:
        kept, _ = sw.ResultsFile.check(path, keys, resume=args.resume)
    except sw.ResultsError as exc:
        raise UsageError(str(exc)) from None
    todo = len(planned) - len({r["run"] for r in kept})
    try:
        with _StopFlag() as stop:
            outcome = _sweep_with_progress(args, sweep, path, keys, todo, stop, err)
    except sw.BackendLost as exc:
        err.print(
            f"[bold red]error:[/] {escape(str(exc))}; the rows written are kept: rerun with "
            "--resume",
            highlight=False,
        )
        return EXIT_FAILED
    have = outcome.already + outcome.ran
    if outcome.interrupted:
        console.print(
            f"[yellow]stopped[/]: {have} of {outcome.planned} runs are in {path}"
            + (f" ({outcome.abandoned} in progress abandoned)" if outcome.abandoned else "")
            + "; continue with --resume"
        )
        return EXIT_INTERRUPTED
    rows, _ = sw.read_rows(path)
    errors = sum(r["status"] != "ok" for r in rows)
    console.print(
        f"{outcome.planned} runs in {path} ({outcome.ran} run now, {outcome.already} already "
        f"there; {outcome.retried} retried after their worker died)"
        + (f'; [red]{errors} failed[/] (see their "error")' if errors else "")
    )
    from minisim import sweep_plot  # scipy and matplotlib: only once the runs are done

    curves = sweep_plot.robustness(sweep, rows)
    if not args.quiet:
        for table in sweep_plot.tables(sweep, curves):
            console.print(table)
    if args.plot:
        for png in sweep_plot.plot(sweep, curves, out):
            console.print(f"plot: {png}")
    return 0


def _sweep_backend(args: argparse.Namespace, todo: int) -> Any:
    from minisim import sweep as sw

    if args.dask is None or todo == 0:  # a pool starts no process until it has work
        return sw.ProcessBackend(max(1, min(args.workers or sw.default_workers(), todo)))
    try:
        backend = sw.DaskBackend(None if args.dask == "local" else args.dask, args.workers)
    except ImportError:
        raise UsageError("--dask needs Dask: pip install 'minisim[dask]'") from None
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"--dask {args.dask}: cannot reach the cluster: {exc}") from None
    return backend


def _sweep_with_progress(
    args: argparse.Namespace,
    sweep: Any,
    path: Path,
    keys: list[str],
    todo: int,
    stop: _StopFlag,
    err: Console,
) -> Any:
    from minisim import sweep as sw

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("runs, {task.fields[failed]} failed"),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    with Progress(*columns, console=err, transient=True, disable=args.quiet) as bar:
        task = bar.add_task(sweep.name, total=len(keys), completed=len(keys) - todo, failed=0)
        failed = 0
        warned = False

        def on_row(row: dict[str, Any]) -> None:
            nonlocal failed
            failed += row["status"] != "ok"
            bar.update(task, advance=1, failed=failed)

        def should_stop() -> bool:
            nonlocal warned
            if stop.requested and not warned:
                warned = True
                bar.update(task, description=f"{sweep.name}: stopping (Ctrl-C again: abandon)")
            return stop.requested

        backend = _sweep_backend(args, todo)  # before the file: a cluster error writes nothing
        try:
            results = sw.ResultsFile.open(path, keys, resume=args.resume)
        except (sw.ResultsError, OSError) as exc:
            backend.close()
            if isinstance(exc, OSError):
                raise UsageError(f"{path}: cannot write the results: {exc.strerror}") from None
            raise UsageError(str(exc)) from None
        if results.dropped:
            err.print(f"[yellow]dropped a half-written last line[/] ({results.dropped} bytes)")
        try:
            return sw.run_sweep(
                sweep,
                results,
                backend,
                trace_dir=path.parent / "traces" if args.trace else None,
                should_stop=should_stop,
                should_abandon=lambda: stop.count >= 2,
                on_row=on_row,
            )
        finally:
            results.close()


_COMMANDS = {
    "run": _cmd_run,
    "recover": _cmd_recover,
    "inspect": _cmd_inspect,
    "reproduce": _cmd_reproduce,
    "sweep": _cmd_sweep,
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
