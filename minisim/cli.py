"""The command line: ``minisim run SCENARIO``, ``sweep FILE`` and the rest (argparse + rich).

Bad input (a scenario error, a bad option) is one clear message on stderr and exit status 2, with
nothing written. Ctrl-C (or SIGTERM) stops the run at the next slice of simulated time, writes the
summary with ``"interrupted": true`` and exits 130; a sweep stops after the runs in progress (a
second Ctrl-C abandons them), keeps every row written and exits 130, resumable.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
from pathlib import Path
from typing import Any

from rich import box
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
    # ASCII digits only: int() also reads other scripts' digits ("٣" is 3), a seed nobody typed.
    value = int(text) if text.isascii() and text.isdigit() else -1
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
    run.add_argument(
        "--no-trace",
        action="store_true",
        help="do not write the MCAP trace (the summary goes to traces/<scenario>-seed<N>"
        ".summary.json, or PATH without .mcap + .summary.json)",
    )
    _add_set(run)
    run.add_argument(
        "--oracle",
        type=Path,
        metavar="ORACLE.json",
        help="the oracle of this scenario (minisim oracle), to report each learner's regret; "
        "default: oracles/<scenario>/oracle-wellbeing.json if it was found for this world",
    )
    run.add_argument(
        "--force",
        action="store_true",
        help="replace existing files at the output paths even if minisim did not write them",
    )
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
    _add_executor(rep)
    rep.add_argument(
        "--resume", action="store_true", help="continue DIR/runs.jsonl: skip the runs there"
    )
    rep.add_argument(
        "--oracle",
        action="store_true",
        help="also find each reading's oracle (minisim oracle, 4 households x 1 day: minutes "
        "per distinct world) and report it and the learners' regret",
    )
    _add_set(rep)
    rep.add_argument("--quiet", action="store_true", help="no progress bar and no table")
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
    _add_executor(swp)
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
    evl = sub.add_parser(
        "evaluate",
        help="the value of fixed policies in a scenario, side by side, on common households",
        description="Evaluate deterministic policies on the households of seeds 0..K-1 (common "
        "random numbers): time-weighted mean wellbeing after the warm-up, paired differences.",
    )
    evl.add_argument("scenario", type=Path, help="scenario file (TOML)")
    evl.add_argument(
        "--policy",
        action="append",
        metavar="paper|hand_rule|FILE|SUMMARY.json#LEARNER",
        help="a policy to evaluate (repeatable; default: paper and hand_rule); the first is the "
        "reference of the differences",
    )
    evl.add_argument("--seeds", type=_positive, default=8, help="households 0..K-1 (default 8)")
    evl.add_argument("--duration", type=_duration, help="simulated time per household")
    evl.add_argument("--out", type=Path, help="JSON output (default evaluations/<scenario>.json)")
    evl.add_argument("--force", action="store_true", help="replace --out even if not minisim's")
    _add_executor(evl)
    _add_set(evl)
    evl.add_argument("--quiet", action="store_true", help="no table")
    orc = sub.add_parser(
        "oracle",
        help="the best fixed policy a local search with common random numbers finds",
        description="Policy-improvement local search over the 16 states' behaviours on the "
        "households of seeds 0..K-1, restarted from Fig. 7, the hand rule, --start policies and "
        "random ones; the winner is evaluated again on fresh households.",
    )
    orc.add_argument("scenario", type=Path, help="scenario file (TOML)")
    orc.add_argument("--seeds", type=_positive, default=4, help="search households (default 4)")
    orc.add_argument(
        "--fresh-seeds",
        type=_positive,
        help="fresh households for the final value (default: as many as --seeds, seeds K..)",
    )
    orc.add_argument("--duration", type=_duration, help="simulated time per household")
    orc.add_argument(
        "--objective",
        choices=("wellbeing", "reward"),
        default="wellbeing",
        help="what the search maximises: mean wellbeing (default) or Eq. 9 reward per hour",
    )
    orc.add_argument(
        "--start",
        action="append",
        metavar="FILE|SUMMARY.json#LEARNER",
        help="another start policy (e.g. a learner's greedy policy; repeatable)",
    )
    orc.add_argument(
        "--random-starts", type=int, default=1, help="random start policies (default 1)"
    )
    orc.add_argument("--seed", type=_seed, default=0, help="seed of the random starts")
    orc.add_argument("--out", type=Path, help="output folder (default oracles/<scenario>/)")
    _add_executor(orc)
    _add_set(orc)
    orc.add_argument("--quiet", action="store_true", help="no tables and no progress")
    return parser


def _add_executor(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers",
        type=_positive,
        help="worker processes, local or of --dask local (default: all cores)",
    )
    parser.add_argument(
        "--dask",
        metavar="local|ADDRESS",
        help='run on Dask: "local" starts a LocalCluster on this machine, tcp://host:8786 '
        "uses a running scheduler",
    )


def _add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set perception.user.miss_rate=0.1 (dotted paths "
        "and values as in a sweep file's [set]; repeatable)",
    )


def _positive(text: str) -> int:
    value = int(text) if text.isascii() and text.isdigit() else 0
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


def _overrides(args: argparse.Namespace) -> dict[str, object]:
    """The scenario overrides of the options: ``--duration`` then every ``--set``; where each
    came from is kept in :data:`_ORIGIN` for the loader's messages."""
    from minisim.scenario import parse_set

    overrides: dict[str, object] = {}
    _ORIGIN.clear()
    if getattr(args, "duration", None):
        overrides["duration"] = args.duration
        _ORIGIN["duration"] = f"--duration {args.duration}"
    for text in args.sets:
        try:
            key, value = parse_set(text)
        except ScenarioError as exc:
            raise UsageError(str(exc)) from None
        if key in overrides:
            raise UsageError(f"--set {text}: {key} is already set by {_ORIGIN[key]}")
        overrides[key] = value
        _ORIGIN[key] = f"--set {text}"
    return overrides


#: Which option gave each override (the loader names it in its messages).
_ORIGIN: dict[str, str] = {}


def _load(path: Path, overrides: dict[str, object]) -> Any:
    try:
        return load_scenario(path, overrides, origin=dict(_ORIGIN))
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the scenario: {exc.strerror}") from None


#: Short names of the behaviours for tables that must fit 80 columns (legend printed below).
_SHORT = {
    "sleep": "sleep",
    "wait": "wait",
    "dance": "dance",
    "play_game": "game",
    "talk_alone": "talk",
    "talk_with_user": "chat",
    "search_information": "search",
    "turn_on_music": "music",
}
_LEGEND = (
    "✓: the paper's Fig. 7 action; tie: no single best action (e.g. never learnt). "
    "game = play_game, talk = talk_alone, chat = talk_with_user, search = "
    "search_information, music = turn_on_music"
)


def _policy_table(summary: dict[str, Any]) -> Table:
    learners = summary["learners"]
    table = Table(title="Greedy policy per state", box=box.SIMPLE_HEAD, pad_edge=False)
    table.add_column("state", no_wrap=True)
    table.add_column("paper", style="bold", no_wrap=True)
    for lid in learners:
        table.add_column(escape(lid), no_wrap=True)
    for state, paper in summary["paper_policy"].items():
        cells = []
        for entry in learners.values():
            action = entry["policy"][state]
            if state in entry.get("tied_states", ()):
                cells.append("[yellow]tie[/]")
            elif action == paper:
                cells.append("[green]✓[/]")
            else:
                cells.append(f"[red]{_SHORT.get(action, escape(action))}[/]")
        table.add_row(state, _SHORT.get(paper, paper), *cells)
    return table


def _learner_table(summary: dict[str, Any]) -> Table:
    table = Table(title=f"Learners ({summary['mode']} mode)", box=box.SIMPLE_HEAD, pad_edge=False)
    judged = any("greedy_value" in e for e in summary["learners"].values())
    regret = any("regret" in e for e in summary["learners"].values())
    columns = ["learner", "Fig. 7", "real upd.", "plan upd."]
    columns += ["value"] if judged else []
    columns += ["regret", "oracle"] if regret else []
    for col in columns:
        table.add_column(col, justify="left" if col == "learner" else "right", no_wrap=True)
    for lid, entry in summary["learners"].items():
        row = [
            escape(lid),
            f"{entry['policy_agreement']}/16",
            str(entry["real_updates"]),
            str(entry["planning_updates"]),
        ]
        if judged:
            row.append(_num(entry.get("greedy_value", {}).get("mean")))
        if regret:
            row += [_num(entry["regret"]["mean"]), f"{entry['oracle_agreement']}/16"]
        table.add_row(*row)
    if judged:
        table.caption = (
            "Fig. 7 / oracle: states agreeing with that policy; value: the greedy policy's mean "
            "wellbeing on held-out households; regret: oracle value − value (docs/model.md §10a)"
        )
    return table


def _robot_table(summary: dict[str, Any]) -> Table:
    """Twins mode: what each learner's own robot lived."""
    window = format_duration(round(summary["window_seconds"] * 1000))
    table = Table(title="Robots (twins mode: one per learner)", box=box.SIMPLE_HEAD, pad_edge=False)
    columns = ("robot", "actions", "failures", f"wellbeing first {window}", f"last {window}")
    for col in columns:
        table.add_column(col, justify="left" if col == "robot" else "right", no_wrap=True)
    for lid, entry in summary["learners"].items():
        first, last = entry["wellbeing"].values()
        table.add_row(
            escape(lid), str(entry["actions"]), str(entry["failures"]), _num(first), _num(last)
        )
    return table


def _num(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def _report(console: Console, output: Any) -> None:
    summary = output.summary
    console.print(_policy_table(summary))
    console.print(_LEGEND, style="dim")
    console.print(_learner_table(summary))
    if summary["mode"] == "twins":
        console.print(_robot_table(summary))
    (k1, first), (k2, last) = summary["wellbeing"].items()
    window = format_duration(round(summary["window_seconds"] * 1000))
    sim = format_duration(round(summary["sim_seconds"] * 1000))
    if summary["mode"] == "twins":
        n = len(summary["learners"])
        console.print(
            f"wellbeing, mean of the {n} robots: first {window} [bold]{_num(first)}[/], last "
            f"{window} [bold]{_num(last)}[/]; totals over the {n} robots: actions "
            f"{summary['actions']}, failures {summary['failures']}"
        )
    else:
        console.print(
            f"wellbeing: first {window} mean [bold]{_num(first)}[/], last {window} mean "
            f"[bold]{_num(last)}[/]; actions {summary['actions']}, failures "
            f"{summary['failures']}"
        )
    console.print(f"{sim} simulated in {summary['wall_seconds']:.2f} s")
    if summary["interrupted"]:
        console.print("[yellow]interrupted[/]: the summary holds the run up to that point")
    console.print(f"summary: {escape(str(output.summary_path))}")
    if output.trace is not None:
        console.print(f"trace: {escape(str(output.trace))} ({output.messages} messages)")


def _cmd_run(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import runner
    from minisim.runner import outputs

    overrides = _overrides(args)
    scenario = _load(args.scenario, overrides)
    name = outputs.safe_component(scenario.name)
    trace = args.out or Path("traces") / f"{name}-seed{args.seed}.mcap"
    spec = runner.RunSpec(
        scenario,
        args.seed,
        mode=args.mode,
        overrides=overrides,
        trace=None if args.no_trace else trace,
        summary=outputs.summary_path(trace, traced=not args.no_trace),
        force=args.force,
        oracle=_oracle_policy(args.oracle, scenario, err),
    )
    try:
        if args.out is not None and args.out.suffix != ".mcap":
            raise runner.OutputError(f"--out {args.out}: a trace's name ends in .mcap")
        runner.check(spec)
    except runner.OutputError as exc:
        raise UsageError(str(exc)) from None
    try:
        with _StopFlag() as stop:
            if args.quiet:
                output = runner.execute(spec, should_stop=stop)
            else:
                output = _run_with_progress(spec, stop, err)
    except OSError as exc:
        where = f"; what the trace holds is kept in {trace}.part" if spec.trace else ""
        err.print(f"[bold red]error:[/] {escape(_os_message(exc))}{escape(where)}", highlight=False)
        return EXIT_FAILED
    if not args.quiet:
        _report(console, output)
    return EXIT_INTERRUPTED if output.summary["interrupted"] else 0


def _oracle_policy(path: Path | None, scenario: Any, err: Console) -> tuple[int, ...] | None:
    """The oracle's policy from ``--oracle``, or from the cached oracle of this world."""
    from minisim import policies
    from minisim.runner import outputs
    from minisim.runner.keys import world_digest

    explicit = path is not None
    if path is None:
        path = Path("oracles") / outputs.safe_component(scenario.name) / "oracle-wellbeing.json"
        if not path.is_file():
            return None
    try:
        data = json.loads(path.read_text())
        policy = policies.from_table(data["policy"], f"{path}: policy")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        if explicit:
            raise UsageError(
                f"--oracle {path}: not an oracle.json of minisim oracle ({exc})"
            ) from None
        return None
    if data.get("world_digest") != world_digest(scenario):
        if explicit:
            err.print(
                f"[yellow]warning:[/] {escape(str(path))} was found for another world (household, "
                "model or sensors differ): regret is against that world's oracle",
                highlight=False,
            )
        else:
            return None
    return policy


def _os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def _run_with_progress(spec: Any, should_stop: _StopFlag, err: Console) -> Any:
    from minisim import runner

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[sim]}"),
        TimeElapsedColumn(),
    )
    total = spec.scenario.duration_ms
    with Progress(*columns, console=err, transient=True) as bar:
        task = bar.add_task(escape(spec.scenario.name), total=total, sim="")

        def progress(done: int, total_ms: int) -> None:
            sim_time = f"{format_duration(done)} / {format_duration(total_ms)}"
            bar.update(task, completed=done, sim=sim_time)

        return runner.execute(spec, progress=progress, should_stop=should_stop)


def _cmd_recover(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.trace.recover import RecoverError, recover

    try:
        out, saved = recover(args.part, args.out)
    except RecoverError as exc:
        raise UsageError(str(exc)) from None
    console.print(f"recovered {saved} messages into {escape(str(out))}")
    return 0


def _cmd_inspect(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.trace.inspect import InspectError, inspect_trace, render

    try:
        info = inspect_trace(args.trace)
    except InspectError as exc:
        raise UsageError(str(exc)) from None
    render(info, console)
    return 0


def _check_executor(args: argparse.Namespace) -> None:
    if args.dask not in (None, "local") and args.workers is not None:
        raise UsageError("--workers sets local workers; a running Dask cluster has its own")
    if args.dask not in (None, "local") and "://" not in args.dask:
        raise UsageError(
            f'--dask: expected "local" or a scheduler address such as '
            f"tcp://host:8786, got {args.dask!r}"
        )


def _report_folder(out: Path, force: bool) -> None:
    """``out`` may hold a reproduction: a new or empty folder, or one minisim wrote."""
    from minisim import reproduce

    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder")
    if out.is_dir() and any(out.iterdir()) and not force:
        own = (out / reproduce.RUNS).exists() or (out / "claims.json").exists()
        if not own:
            raise UsageError(
                f"--out {out}: a folder that holds files minisim reproduce did not write; "
                "choose another --out"
            )


def _cmd_reproduce(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import reproduce
    from minisim.runner import outputs

    _check_executor(args)
    readings = args.readings or list(DEFAULT_READINGS)
    unknown = [r for r in readings if r not in READINGS]
    if unknown:
        raise UsageError(f"unknown reading {unknown[0]!r}; expected one of {', '.join(READINGS)}")
    base = _overrides(args)
    scenario = _load(args.scenario, base)
    overrides = {r: {**base, **READINGS[r]} for r in readings}
    try:  # every reading's overrides are checked before any worker starts
        tasks = reproduce.plan(args.scenario, overrides, list(range(args.seeds)))
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    out = args.out or Path("reports") / outputs.safe_component(scenario.name)
    _report_folder(out, force=False)
    path = out / reproduce.RUNS
    keys = [t.key for t in tasks]
    outcome, rows = _run_plan(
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
    oracles = _reading_oracles(args, tasks, readings, out, console, err) if args.oracle else None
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

    from minisim import oracle
    from minisim.config import DAY
    from minisim.readings import slug
    from minisim.runner import outputs
    from minisim.runner.keys import world_digest

    found: dict[str, tuple[int, ...]] = {}
    by_world: dict[str, tuple[int, ...]] = {}
    with _StopFlag() as stop:
        run, backend, results = _evaluation_runner(
            args, out / "oracle-evaluations.jsonl", err, stop
        )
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
        except _Stopped:
            console.print("[yellow]stopped[/] while searching the oracles: run again to continue")
            return None
        finally:
            results.close()
            backend.close()
    return found


def _claims_table(table: list[dict[str, Any]], reading: str) -> Table:
    from minisim.reproduce import _ci, _fmt, _holds

    out = Table(title=f"Claims under the {escape(reading)!s} reading", box=box.SIMPLE_HEAD)
    for col in ("claim", "paper", "ours", "95 % CI", "holds"):
        out.add_column(col, justify="left" if col == "claim" else "right")
    for row in table:
        if row["reading"] != reading:
            continue
        out.add_row(
            escape(row["claim"]),
            _fmt(row["paper"]),
            _fmt(row["ours_mean"]),
            _ci(row),
            _holds(row),
        )
    return out


def _run_plan(
    args: argparse.Namespace, title: str, tasks: list[Any], path: Path, err: Console
) -> tuple[Any, list[dict[str, Any]]]:
    """Run ``tasks`` on the executor the options choose, appending rows to ``path`` (resumable),
    with a progress bar. Returns (outcome, every row in the file), or (None, []) when the
    executor was lost (the rows written are kept)."""
    from minisim.runner import executor as ex

    keys = [t.key for t in tasks]
    try:
        kept, _ = ex.ResultsFile.check(path, keys, resume=args.resume)
    except ex.ResultsError as exc:
        raise UsageError(str(exc)) from None
    todo = len(keys) - len({r["run"] for r in kept})
    try:
        with _StopFlag() as stop:
            outcome = _plan_with_progress(args, title, tasks, path, todo, stop, err)
    except ex.BackendLost as exc:
        err.print(
            f"[bold red]error:[/] {escape(str(exc))}; the rows written are kept: rerun with "
            "--resume",
            highlight=False,
        )
        return None, []
    rows, _ = ex.read_rows(path)
    return outcome, rows


def _cmd_sweep(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import sweep as sw
    from minisim.sweep_file import load_sweep

    _check_executor(args)
    try:
        sweep = load_sweep(args.file)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    from minisim.runner import outputs

    out = args.out or Path("sweeps") / outputs.safe_component(sweep.name)
    path = out / sw.RESULTS
    trace_dir = path.parent / "traces" if args.trace else None
    tasks = sw.tasks(sweep, sweep.runs(), trace_dir)
    outcome, rows = _run_plan(args, escape(sweep.name), tasks, path, err)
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
        f"{outcome.planned} runs in {escape(str(path))} ({outcome.ran} run now, "
        f"{outcome.already} already there; {outcome.retried} retried after their worker died)"
        + (f'; [red]{errors} failed[/] (see their "error")' if errors else "")
    )
    from minisim import sweep_plot  # scipy and matplotlib: only once the runs are done

    curves = sweep_plot.robustness(sweep, rows)
    if not args.quiet:
        for table in sweep_plot.tables(sweep, curves):
            console.print(table)
    if args.plot:
        for png in sweep_plot.plot(sweep, curves, out):
            console.print(f"plot: {escape(str(png))}")
    return 0


def _backend(args: argparse.Namespace, todo: int) -> Any:
    from minisim.runner import executor as ex

    if args.dask is None or todo == 0:  # a pool starts no process until it has work
        return ex.ProcessBackend(max(1, min(args.workers or ex.default_workers(), todo)))
    try:
        backend = ex.DaskBackend(None if args.dask == "local" else args.dask, args.workers)
    except ImportError:
        raise UsageError("--dask needs Dask: pip install 'minisim[dask]'") from None
    except (OSError, TimeoutError) as exc:
        raise UsageError(f"--dask {args.dask}: cannot reach the cluster: {exc}") from None
    return backend


def _plan_with_progress(
    args: argparse.Namespace,
    title: str,
    tasks: list[Any],
    path: Path,
    todo: int,
    stop: _StopFlag,
    err: Console,
) -> Any:
    from minisim.runner import executor as ex

    keys = [t.key for t in tasks]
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
        task = bar.add_task(title, total=len(keys), completed=len(keys) - todo, failed=0)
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
                bar.update(task, description=f"{title}: stopping (Ctrl-C again: abandon)")
            return stop.requested

        backend = _backend(args, todo)  # before the file: a cluster error writes nothing
        try:
            results = ex.ResultsFile.open(path, keys, resume=args.resume)
        except (ex.ResultsError, OSError) as exc:
            backend.close()
            if isinstance(exc, OSError):
                raise UsageError(f"{path}: cannot write the results: {exc.strerror}") from None
            raise UsageError(str(exc)) from None
        if results.dropped:
            err.print(f"[yellow]dropped a half-written last line[/] ({results.dropped} bytes)")
        try:
            return ex.run_all(
                tasks,
                results,
                backend,
                should_stop=should_stop,
                should_abandon=lambda: stop.count >= 2,
                on_row=on_row,
            )
        finally:
            results.close()


def _policy_specs(specs: list[str], model: Any) -> list[tuple[str, tuple[int, ...]]]:
    """``--policy`` values as (label, policy): a name, a policy file or SUMMARY.json#learner."""
    from minisim import policies

    out = []
    for spec in specs:
        try:
            if spec in policies.NAMED:
                out.append((spec, policies.named(spec, model)))
            else:
                policy, label = policies.from_file(spec)
                out.append((label, policy))
        except policies.PolicyError as exc:
            raise UsageError(f"--policy {spec}: {exc}") from None
    labels = [label for label, _ in out]
    for i, label in enumerate(labels):
        if labels.count(label) > 1:
            out[i] = (f"{label} ({i + 1})", out[i][1])
    return out


class _Stopped(Exception):
    """A stop request ended an executor plan: the rows written are kept (resumable)."""


def _evaluation_runner(args: argparse.Namespace, path: Path, err: Console, stop: _StopFlag):
    """``run(tasks) -> rows`` on the executor the options choose, appending to ``path`` (the
    caller closes the returned backend and results file)."""
    from minisim.runner import executor as ex

    backend = _backend(args, 2)
    try:
        results = ex.ResultsFile.open(path, None, resume=True)
    except (ex.ResultsError, OSError) as exc:
        backend.close()
        message = exc.strerror if isinstance(exc, OSError) else str(exc)
        raise UsageError(f"{path}: cannot write the evaluations: {message}") from None

    def run(plan: list[Any]) -> list[dict[str, Any]]:
        outcome = ex.run_all(
            plan,
            results,
            backend,
            should_stop=stop,
            should_abandon=lambda: stop.count >= 2,
            keep_open=True,
        )
        if outcome.interrupted:
            raise _Stopped()
        keys = {t.key for t in plan}
        return [r for r in results.rows if r["run"] in keys]

    return run, backend, results


def _value_table(rows: list[dict[str, Any]], title: str) -> Table:
    reference = rows[0]["label"] if rows else ""
    table = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("policy", "value [95 % CI]", f"Δ vs {reference} [paired CI]", "reward/h", "fail"):
        table.add_column(col, justify="left" if col == "policy" else "right", no_wrap=True)
    for row in rows:
        w, d = row["wellbeing"], row["vs_reference"]
        failed = row["failure_share"]["mean"]
        table.add_row(
            escape(row["label"]),
            f"{_num(w['mean'])} {_interval(w['ci'])}",
            f"{_num(d['mean'])} {_interval(d['paired_ci'])}",
            _num(row["reward_per_hour"]["mean"]),
            "–" if failed is None else f"{failed:.0%}",
        )
    return table


def _interval(ci: list[float | None]) -> str:
    low, high = ci
    return "" if low is None else f"[{low:.1f}, {high:.1f}]"


def _cmd_evaluate(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import evaluate as ev
    from minisim.runner import outputs

    _check_executor(args)
    overrides = _overrides(args)
    scenario = _load(args.scenario, overrides)
    labelled = _policy_specs(args.policy or ["paper", "hand_rule"], scenario.model)
    out = args.out or Path("evaluations") / f"{outputs.safe_component(scenario.name)}.json"
    try:
        outputs.check_output(out, outputs.EVALUATION, inputs=[args.scenario], force=args.force)
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None
    seeds = list(range(args.seeds))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp, _StopFlag() as stop:
        run, backend, results = _evaluation_runner(args, Path(tmp) / "evaluations.jsonl", err, stop)
        table = ev.Table()
        try:
            with err.status(f"evaluating {len(labelled)} policies on {len(seeds)} households"):
                ev.evaluate_into(table, scenario, [p for _, p in labelled], seeds, run)
        except _Stopped:
            console.print("[yellow]stopped[/]: nothing written")
            return EXIT_INTERRUPTED
        finally:
            results.close()
            backend.close()
    rows = ev.compare(table, labelled, seeds)
    report = {
        "scenario": scenario.name,
        "overrides": {k: str(v) for k, v in overrides.items()},
        "seeds": seeds,
        "duration_seconds": scenario.duration_ms / 1000,
        "warmup_seconds": scenario.metrics.warmup_ms / 1000,
        "definition": "value = time-weighted mean wellbeing (Eq. 10) after the warm-up, per "
        "seed; differences are paired per seed (common random numbers)",
        "policies": rows,
    }
    outputs.write_json(out, report)
    if not args.quiet:
        window = format_duration(scenario.duration_ms)
        title = (
            f"Policy values: {escape(scenario.name)}, {len(seeds)} households x {window}, after "
            f"{format_duration(scenario.metrics.warmup_ms)}"
        )
        console.print(_value_table(rows, title))
    console.print(f"evaluation: {escape(str(out))}")
    return 0


def _cmd_oracle(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import oracle
    from minisim.runner import outputs

    _check_executor(args)
    overrides = _overrides(args)
    scenario = _load(args.scenario, overrides)
    starts = _policy_specs(args.start or [], scenario.model)
    out = args.out or Path("oracles") / outputs.safe_component(scenario.name)
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder")
    evaluations = out / "evaluations.jsonl"
    target = out / f"oracle-{args.objective}.json"
    try:
        outputs.check_output(target, outputs.ORACLE, inputs=[args.scenario])
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None
    seeds = list(range(args.seeds))
    fresh = list(range(args.seeds, args.seeds + (args.fresh_seeds or args.seeds)))

    def on_pass(record: dict[str, Any]) -> None:
        if not args.quiet:
            err.print(
                f"{escape(record['restart'])}: sweep {record['sweep']}, search value "
                f"{record['score']:.2f} ({len(record['changed'])} states changed)",
                highlight=False,
            )

    with _StopFlag() as stop:
        run, backend, results = _evaluation_runner(args, evaluations, err, stop)
        try:
            found = oracle.search(
                scenario,
                seeds,
                fresh,
                run,
                starts=starts,
                random_starts=args.random_starts,
                seed=args.seed,
                objective=args.objective,
                on_pass=on_pass,
            )
        except _Stopped:
            console.print(
                f"[yellow]stopped[/]: the evaluations so far are in {escape(str(evaluations))}; "
                "run the same command again to continue"
            )
            return EXIT_INTERRUPTED
        finally:
            results.close()
            backend.close()
    from minisim.runner.keys import world_digest

    found = {
        "scenario": scenario.name,
        "world_digest": world_digest(scenario),
        "overrides": {k: str(v) for k, v in overrides.items()},
        "duration_seconds": scenario.duration_ms / 1000,
        "warmup_seconds": scenario.metrics.warmup_ms / 1000,
        **found,
    }
    outputs.write_json(target, found)
    if not args.quiet:
        console.print(_oracle_table(found))
        console.print(_value_table(found["fresh"], "On fresh households (not used by the search)"))
    value = found["value"]
    console.print(
        f"oracle ({args.objective}): {_num(value['mean'])} {_interval(value['ci'])} on "
        f"{len(fresh)} fresh households (search value {_num(found['search_value'])}); "
        f"{found['agreement_with_paper']}/16 states as Fig. 7; {found['evaluations']} policies "
        f"evaluated; {escape(str(target))}"
    )
    return 0


def _oracle_table(found: dict[str, Any]) -> Table:
    from minisim.spaces import BEHAVIOURS, PAPER_POLICY, STATE_LABELS

    table = Table(title="The oracle's policy beside Fig. 7", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("state", "oracle", "paper"):
        table.add_column(col, no_wrap=True)
    for s, label in enumerate(STATE_LABELS):
        mine, paper = found["policy"][label], BEHAVIOURS[PAPER_POLICY[s]]
        cell = "[green]✓[/]" if mine == paper else f"[bold]{_SHORT.get(mine, mine)}[/]"
        table.add_row(label, cell, _SHORT.get(paper, paper))
    return table


_COMMANDS = {
    "run": _cmd_run,
    "recover": _cmd_recover,
    "inspect": _cmd_inspect,
    "reproduce": _cmd_reproduce,
    "sweep": _cmd_sweep,
    "evaluate": _cmd_evaluate,
    "oracle": _cmd_oracle,
}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``minisim`` console script; returns the exit status."""
    # soft_wrap: a message is one line however narrow the terminal or pipe (grep-able); the
    # tables are laid out to fit 80 columns.
    console, err = Console(soft_wrap=True), Console(stderr=True, soft_wrap=True)
    try:
        args = build_parser().parse_args(argv)
        return _COMMANDS[args.command](args, console, err)
    except UsageError as exc:
        err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
        return EXIT_USAGE
    except KeyboardInterrupt:  # before a command's own stop handling is in place
        err.print("[yellow]interrupted[/] before the run started: nothing written")
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
