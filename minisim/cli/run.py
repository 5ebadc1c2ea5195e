"""``minisim run``, ``recover`` and ``inspect``: one run, its tables, its trace."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.progress import (
    BarColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table

from minisim.cli.common import (
    EXIT_FAILED,
    EXIT_INTERRUPTED,
    LEGEND,
    UsageError,
    claim_outputs,
    load_checked,
    named_in_utf8,
    num_text,
    option_overrides,
    os_message,
)
from minisim.cli.stopping import StopFlag
from minisim.model.spaces import SHORT_NAMES
from minisim.textfile import missing
from minisim.units import format_duration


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
                cells.append(f"[red]{SHORT_NAMES.get(action, escape(action))}[/]")
        table.add_row(state, SHORT_NAMES.get(paper, paper), *cells)
    return table


#: What the run's failures count (D-6), where the run prints them.
FAILURES = "behaviours that failed at their start or lost what they needed, D-6"


def _window(summary: dict[str, Any]) -> str:
    """The span of the first and last means: the window, or the whole run if shorter."""
    return format_duration(round(min(summary["window_seconds"], summary["sim_seconds"]) * 1000))


def _learner_table(summary: dict[str, Any], scenario: Any = None) -> Table:
    title = f"Learners ({summary['mode']} mode)"
    if summary["mode"] == "shared" and summary.get("acting"):
        title = f"Learners (shared mode: {summary['acting']} acts, every learner learns from it)"
    table = Table(title=escape(title), box=box.SIMPLE_HEAD, pad_edge=False)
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
            row.append(num_text(entry.get("greedy_value", {}).get("mean")))
        if regret:
            row += [num_text(entry["regret"]["mean"]), f"{entry['oracle_agreement']}/16"]
        table.add_row(*row)
    if judged:
        table.caption = (
            "Fig. 7"
            + (" / oracle" if regret else "")
            + ": states agreeing with that policy; value: the greedy policy's mean wellbeing "
            f"(0–100) on {_judged_on(summary)}{_judged_days(summary, scenario)}"
            + _alike(summary)
            + (
                "; regret: the oracle's policy's value on the same households − value; oracle: "
                f"{escape(str(summary.get('oracle', {}).get('path', '?')))}"
                if regret
                else ""
            )
            + " (docs/model.md §10a)"
        )
    return table


def _judged_on(summary: dict[str, Any]) -> str:
    """``4 held-out households of 1d, after a 1h warm-up``, from the first judged learner."""
    on = next((e["judged_on"] for e in summary["learners"].values() if "judged_on" in e), None)
    if not on:
        return "held-out households"
    return (
        f"{on['households']} held-out households of {format_duration(round(on['seconds'] * 1000))}"
        f", after a {format_duration(round(on['warmup_seconds'] * 1000))} warm-up"
    )


def _judged_days(summary: dict[str, Any], scenario: Any) -> str:
    """For a household whose days differ (D-26, D-29): the weekdays its judging households
    start on (D-30, D-31); all on one weekday when it starts on a fixed date."""
    from minisim.model.config import weekly_routine

    on = next((e["judged_on"] for e in summary["learners"].values() if "judged_on" in e), None)
    if scenario is None or not on or not weekly_routine(scenario):
        return ""
    if scenario.start_day != "by_seed":
        return (
            f', each starting {scenario.start:%a %H:%M} (start_day = "fixed": a day of judging '
            "meets this household's week on that weekday only)"
        )
    import datetime as dt

    from minisim.runner.policy_value import heldout_seeds

    seeds = heldout_seeds(int(summary["seed"]), on["households"], weekly=True)
    days = [(scenario.start + dt.timedelta(days=s % 7)).strftime("%a") for s in seeds]
    return f", starting on {', '.join(days)}"


def _alike(summary: dict[str, Any]) -> str:
    """A caption's note on learners whose greedy policies have the very same value: with common
    random numbers that means they acted alike wherever those households asked them to act."""
    by_value: dict[str, list[str]] = {}
    for lid, entry in summary["learners"].items():
        value = entry.get("greedy_value")
        if value and value.get("mean") is not None:
            by_value.setdefault(repr((value["mean"], value.get("ci"))), []).append(lid)
    groups = [ids for ids in by_value.values() if len(ids) > 1]
    return "".join(
        f"; {escape(', '.join(ids[:-1]))} and {escape(ids[-1])} have the same value: on those "
        "households their greedy policies act alike wherever they are asked to act"
        for ids in groups
    )


def _robot_table(summary: dict[str, Any]) -> Table:
    """Twins mode: what each learner's own robot lived."""
    window = _window(summary)
    table = Table(title="Robots (twins mode: one per learner)", box=box.SIMPLE_HEAD, pad_edge=False)
    columns = ("robot", "actions", "failures", f"wellbeing first {window}", f"last {window}")
    for col in columns:
        table.add_column(col, justify="left" if col == "robot" else "right", no_wrap=True)
    for lid, entry in summary["learners"].items():
        first, last = entry["wellbeing"].values()
        table.add_row(
            escape(lid),
            str(entry["actions"]),
            str(entry["failures"]),
            num_text(first),
            num_text(last),
        )
    return table


def _report(console: Console, output: Any, duration_ms: int, scenario: Any = None) -> None:
    summary = output.summary
    console.print(_policy_table(summary))
    console.print(LEGEND, style="dim")
    console.print(_learner_table(summary, scenario))
    if summary["mode"] == "twins":
        console.print(_robot_table(summary))
    (k1, first), (k2, last) = summary["wellbeing"].items()
    window = _window(summary)
    sim = format_duration(round(summary["sim_seconds"] * 1000))
    if summary["mode"] == "twins":
        n = len(summary["learners"])
        console.print(
            f"wellbeing (0–100), mean of the {n} robots: first {window} "
            f"[bold]{num_text(first)}[/], last {window} [bold]{num_text(last)}[/]; totals over "
            f"the {n} robots: actions {summary['actions']}, failures {summary['failures']} "
            f"({FAILURES})"
        )
    else:
        console.print(
            f"wellbeing (0–100): first {window} mean [bold]{num_text(first)}[/], last {window} "
            f"mean [bold]{num_text(last)}[/]; actions {summary['actions']}, failures "
            f"{summary['failures']} ({FAILURES})"
        )
    console.print(f"{sim} simulated in {summary['wall_seconds']:.2f} s")
    if summary["interrupted"] and summary["sim_seconds"] * 1000 >= duration_ms:
        console.print(
            "[yellow]interrupted[/] while judging the greedy policies: the run is complete, "
            "the summary has no judging figures"
        )
    elif summary["interrupted"]:
        console.print("[yellow]interrupted[/]: the summary holds the run up to that point")
    console.print(f"summary: {escape(str(output.summary_path))}")
    if output.trace is not None:
        console.print(f"trace: {escape(str(output.trace))} ({output.messages} messages)")


def _check_encodable(trace: Path, args: argparse.Namespace, name: str) -> None:
    """Refuse (a usage error, before the run) default output names made of a scenario ``name``
    that would not be its UTF-8 bytes on disk: a non-ASCII name where the file-name encoding is
    ASCII (``LANG=C``), which the trace's writing process died on, or another one (Latin-1).
    No other name is made up, so a run's default files are named the same under every locale.
    Quoted with ``ascii()``: the terminal is no UTF-8 one."""
    from minisim.runner import outputs

    encoding = sys.getfilesystemencoding()
    summary = outputs.summary_path(trace, traced=not args.no_trace)
    for path in (summary,) if args.no_trace else (trace, summary):
        if not named_in_utf8(path, encoding):
            raise UsageError(
                f"{args.scenario}: name: the default file name {ascii(str(path))} of the name "
                f"{ascii(name)} cannot be written in UTF-8 under this system's file-name "
                f"encoding ({encoding}): choose one with --out, or run it under a UTF-8 locale "
                "(LANG=C.UTF-8)"
            )


def cmd_run(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim import runner
    from minisim.runner import outputs

    overrides = option_overrides(args)
    if args.mode and "learning.mode" in overrides:
        raise UsageError("--mode and --set learning.mode both set the mode: give it once")
    scenario = load_checked(args.scenario, overrides)
    name = outputs.safe_component(scenario.name)
    trace = args.out or Path("traces") / f"{name}-seed{args.seed}.mcap"
    if args.out is None:
        _check_encodable(trace, args, scenario.name)
    spec = runner.RunSpec(
        scenario,
        args.seed,
        mode=args.mode,
        overrides=overrides,
        trace=None if args.no_trace else trace,
        summary=outputs.summary_path(trace, traced=not args.no_trace),
        force=args.force,
        **_oracle_fields(args.oracle, scenario, err),
    )
    try:
        if args.out is not None and args.out.suffix != ".mcap":
            hint = ""
            if args.no_trace and args.out.name.endswith(".summary.json"):
                named = args.out.with_name(args.out.name.removesuffix(".summary.json") + ".mcap")
                hint = f" (with --no-trace, --out {named} writes {args.out})"
            raise runner.OutputError(f"--out {args.out}: a trace's name ends in .mcap{hint}")
        runner.check(spec)
    except runner.OutputError as exc:
        raise UsageError(str(exc)) from None
    plot = None
    if args.plot:  # checked with the other outputs, before the run
        from minisim.cli.plot import check_plot
        from minisim.runner.run import input_files

        plot = outputs.plot_path(spec.summary_path)
        check_plot(plot, inputs=input_files(scenario), force=args.force)
    # One writer per output, from here to the last of them (nothing is written yet).
    claim = claim_outputs([spec.trace, spec.summary_path, plot])
    # One stop flag from the run's start to its last output: Ctrl-C during the judging or the
    # plot is a request too (a KeyboardInterrupt there would leave a traceback, or a message
    # saying that nothing was written).
    with claim, StopFlag() as stop:
        try:
            if args.quiet:
                output = runner.execute(spec, should_stop=stop)
            else:
                output = _run_with_progress(spec, stop, err)
        except runner.OutputError as exc:  # a run killed since the check left its .part
            raise UsageError(str(exc)) from None
        except OSError as exc:
            part = Path(f"{trace}.part")
            kept = spec.trace is not None and part.is_file()
            where = f"; what the trace holds is kept in {part}" if kept else ""
            err.print(
                f"[bold red]error:[/] {escape(os_message(exc))}{escape(where)}", highlight=False
            )
            return EXIT_FAILED
        stopped_before = stop.requested
        if not args.quiet:
            _report(console, output, spec.scenario.duration_ms, spec.scenario)
        if plot is not None:
            from minisim.cli.plot import write_plot
            from minisim.report import run_plot

            picture = run_plot.from_summary(output.summary, str(output.summary_path))
            if not write_plot(picture, plot, err):
                return EXIT_FAILED
            if not args.quiet:
                console.print(f"plot: {escape(str(plot))}")
    if output.summary["interrupted"]:
        return EXIT_INTERRUPTED
    if stop.requested:
        what = "the plot" if plot is not None and not stopped_before else "the summary"
        err.print(
            f"[yellow]interrupted[/] while writing {what}: every output is complete",
            highlight=False,
        )
        return EXIT_INTERRUPTED
    return 0


def _oracle_fields(path: Path | None, scenario: Any, err: Console) -> dict[str, Any]:
    """``RunSpec``'s ``oracle`` and ``oracle_source`` from ``--oracle``, or from the cached
    oracle of this world (none: no fields)."""
    from minisim.model import policies
    from minisim.runner import outputs
    from minisim.runner.keys import world_digest

    explicit = path is not None
    if path is None:
        path = Path("oracles") / outputs.safe_component(scenario.name) / "oracle-wellbeing.json"
        if not path.is_file():
            return {}
    if explicit and not path.is_file():
        what = "not a regular file (a folder or a device)" if path.exists() else missing(path)
        raise UsageError(f"--oracle {path}: {what}: expected the oracle JSON minisim oracle writes")
    from minisim.textfile import TextFileError, read_text

    try:
        data = json.loads(read_text(path))
        table = data.get("policy") if isinstance(data, dict) else None
        if not isinstance(table, dict) or "restarts" not in data:
            raise ValueError("no oracle 'policy' table and search record")
        policy = policies.from_table(table, f"{path}: policy")
        value = data.get("value")
        if not isinstance(value, dict) or not isinstance(value.get("mean"), int | float):
            raise ValueError("the search found no value (its runs were within the warm-up)")
    except (OSError, ValueError, TypeError, TextFileError) as exc:
        if explicit:
            raise UsageError(
                f"--oracle {path}: not a usable oracle of minisim oracle: {exc}"
            ) from None
        return {}
    if data.get("world_digest") != world_digest(scenario):
        if explicit:
            err.print(
                f"[yellow]warning:[/] {escape(str(path))} was found for another world (household, "
                "model or sensors differ): regret is against that world's oracle",
                highlight=False,
            )
        else:
            return {}
    source = {
        "path": str(path),
        "objective": data.get("objective"),
        "world_digest": data.get("world_digest"),
        "duration_seconds": data.get("duration_seconds"),
        "seeds": data.get("seeds"),
        "value": data.get("value"),
    }
    return {"oracle": policy, "oracle_source": source}


def _run_with_progress(spec: Any, should_stop: StopFlag, err: Console) -> Any:
    from minisim import runner

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        TextColumn("{task.fields[sim]}"),
        TimeElapsedColumn(),
    )
    total = spec.scenario.duration_ms
    # Not on a terminal (a log file, a pipe) the bar would leave only an empty line.
    with Progress(*columns, console=err, transient=True, disable=not err.is_terminal) as bar:
        task = bar.add_task(escape(spec.scenario.name), total=total, sim="")

        def progress(done: int, total_ms: int) -> None:
            sim_time = f"{format_duration(done)} / {format_duration(total_ms)}"
            bar.update(task, completed=done, sim=sim_time)

        return runner.execute(spec, progress=progress, should_stop=should_stop)


def cmd_recover(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs
    from minisim.trace.recover import RecoverError, default_output, is_finished, recover

    if args.out is not None and args.out.suffix != ".mcap":
        raise UsageError(f"--out {args.out}: a trace's name ends in .mcap")
    name = args.part.name
    if name.endswith(".part") and outputs.busy(args.part.with_name(name[: -len(".part")])):
        raise UsageError(
            f"{args.part}: another minisim run is writing it; recover it once that run has "
            "ended or been killed"
        )
    target = args.out or default_output(args.part)
    # (no folder: recover says it cannot write there, and none is made)
    with claim_outputs([target] if target.parent.is_dir() else []):
        try:
            result = recover(args.part, args.out)
        except RecoverError as exc:
            raise UsageError(str(exc)) from None
    out, saved = result
    console.print(f"recovered {saved} messages into {escape(str(out))}")
    if result.note:
        console.print(f"[yellow]{escape(result.note)}[/]")
    elif not args.part.name.endswith(".part") and is_finished(args.part):
        # (A killed run's .part may end as a finished file too: its writing process finishes
        # what it received when the pipe closes. It still needed recovering.)
        from minisim.trace.reading import summary_damage

        damage = summary_damage(args.part)
        if damage:
            console.print(
                f"[yellow]{escape(str(args.part))}: {escape(damage)}[/]: the copy's summary and "
                "index are rebuilt from its records"
            )
            return 0
        console.print(
            f"{escape(str(args.part))} was a finished trace, not a killed run's .part: nothing "
            "needed recovering (the copy holds the same messages)"
        )
    return 0


def _foreign_mcap(path: Path) -> bool:
    """An MCAP file (its magic) whose header does not name minisim as its writer."""
    from minisim.runner import outputs

    try:
        with path.open("rb") as f:
            magic = f.read(len(outputs.MCAP_MAGIC))
    except OSError:
        return False  # inspect says why it cannot read it
    return magic == outputs.MCAP_MAGIC and not outputs.is_own(outputs.TRACE, path)


def cmd_inspect(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs
    from minisim.trace.inspect import InspectError, inspect_trace, render

    name = args.trace.name
    if name.endswith(".part") and outputs.busy(args.trace.with_name(name[: -len(".part")])):
        raise UsageError(
            f"{args.trace}: a minisim run is writing it: inspect the trace once that run has "
            "ended (or recover it once the run has been killed)"
        )
    if args.trace.is_file() and _foreign_mcap(args.trace):
        raise UsageError(
            f"{args.trace}: an MCAP file that minisim did not write; inspect reads minisim's "
            "traces (other MCAP files: the mcap CLI, Foxglove)"
        )
    try:
        info = inspect_trace(args.trace)
    except InspectError as exc:
        raise UsageError(str(exc)) from None
    render(info, console)
    if info["warning"]:  # what was readable is shown: a damaged chunk is a warning, exit 0
        err.print(f"[yellow]warning:[/] {escape(info['warning'])}", highlight=False)
    return 0
