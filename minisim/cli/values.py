"""``minisim evaluate`` and ``oracle``: what fixed policies are worth, and the best one."""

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
    ci_text,
    claim_outputs,
    default_out,
    evaluation_runner,
    load_checked,
    num_text,
    option_overrides,
    os_message,
    policy_specs,
    value_table,
    write_failed,
)
from minisim.cli.stopping import StopFlag
from minisim.model.spaces import SHORT_NAMES
from minisim.runner.executor import Stopped
from minisim.runner.results import ResultsWriteError
from minisim.runner.run import input_files
from minisim.units import format_duration


def _check_longer_than_warmup(scenario: Any) -> None:
    """A value is measured after the warm-up: a run no longer than it has none."""
    if scenario.duration_ms <= scenario.metrics.warmup_ms:
        raise UsageError(
            f"the value is measured after the warm-up ([metrics] warmup = "
            f"{format_duration(scenario.metrics.warmup_ms)}): the duration "
            f"({format_duration(scenario.duration_ms)}) must be longer; pass a longer "
            "--duration or --set metrics.warmup=..."
        )


def _policy_files(specs: list[str]) -> list[Path]:
    """The files behind ``--policy``/``--start`` values (inputs: never outputs)."""
    from minisim.model import policies

    return [Path(policies.split_spec(spec)[0]) for spec in specs if spec not in policies.NAMED]


def cmd_evaluate(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs

    check_executor(args)
    overrides = option_overrides(args)
    scenario = load_checked(args.scenario, overrides)
    _check_longer_than_warmup(scenario)
    labelled = policy_specs(args.policy or ["paper", "hand_rule"], scenario.model)
    out = args.out or default_out(
        Path("evaluations") / f"{outputs.safe_component(scenario.name)}.json",
        args.scenario,
        scenario.name,
    )
    try:
        inputs = [*input_files(scenario), *_policy_files(args.policy or [])]
        outputs.check_output(out, outputs.EVALUATION, inputs=inputs, force=args.force)
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None
    with claim_outputs([out]):  # one writer per output, until it is written
        return _evaluate(args, console, err, scenario, labelled, overrides, out)


def _evaluate(
    args: argparse.Namespace,
    console: Console,
    err: Console,
    scenario: Any,
    labelled: list[tuple[str, tuple[int, ...]]],
    overrides: dict[str, Any],
    out: Path,
) -> int:
    from minisim.runner import outputs
    from minisim.runner import policy_value as ev

    seeds = list(range(args.seeds))
    import tempfile

    with tempfile.TemporaryDirectory() as tmp, StopFlag() as stop:
        run, backend, results = evaluation_runner(args, Path(tmp) / "evaluations.jsonl", err, stop)
        table = ev.Table()
        try:
            with err.status(f"evaluating {len(labelled)} policies on {len(seeds)} households"):
                ev.evaluate_into(table, scenario, [p for _, p in labelled], seeds, run)
        except Stopped:
            console.print("[yellow]stopped[/]: nothing written")
            return EXIT_INTERRUPTED
        except ev.EvaluationFailed as exc:
            err.print(f"[bold red]error:[/] {escape(str(exc))}; nothing written", highlight=False)
            return EXIT_FAILED
        except ResultsWriteError as exc:  # its evaluations go to a temporary folder
            err.print(
                f"[bold red]error:[/] {escape(os_message(exc))}; nothing written", highlight=False
            )
            return EXIT_FAILED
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
        console.print(value_table(rows, title))
    console.print(f"evaluation: {escape(str(out))}")
    return 0


def cmd_oracle(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.runner import outputs

    check_executor(args)
    overrides = option_overrides(args)
    scenario = load_checked(args.scenario, overrides)
    _check_longer_than_warmup(scenario)
    starts = policy_specs(args.start or [], scenario.model, option="--start")
    out = args.out or default_out(
        Path("oracles") / outputs.safe_component(scenario.name), args.scenario, scenario.name
    )
    if out.exists() and not out.is_dir():
        raise UsageError(f"--out {out}: not a folder")
    own = ("oracle-*.json", "evaluations.jsonl")
    if (
        out.is_dir()
        and not args.force
        and any(not outputs.is_lock_file(p) for p in out.iterdir())
        and not any(next(out.glob(pattern), None) for pattern in own)
    ):
        raise UsageError(
            f"--out {out}: a folder that holds files minisim oracle did not write; choose "
            "another --out (by default the oracle goes to oracles/<scenario>/)"
        )
    target = out / f"oracle-{args.objective}.json"
    try:
        inputs = [*input_files(scenario), *_policy_files(args.start or [])]
        outputs.check_output(target, outputs.ORACLE, inputs=inputs, force=args.force)
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None
    with claim_outputs([target]):  # one writer per output, until it is written
        return _oracle(args, console, err, scenario, starts, overrides, out, target)


def _oracle(
    args: argparse.Namespace,
    console: Console,
    err: Console,
    scenario: Any,
    starts: list[tuple[str, tuple[int, ...]]],
    overrides: dict[str, Any],
    out: Path,
    target: Path,
) -> int:
    from minisim.runner import outputs
    from minisim.runner.policy_value import EvaluationFailed
    from minisim.studies import oracle

    if target.exists() and not args.quiet:
        err.print(f"replacing the oracle found earlier in {escape(str(target))}", highlight=False)
    evaluations = out / "evaluations.jsonl"
    seeds = list(range(args.seeds))
    fresh = list(range(args.seeds, args.seeds + (args.fresh_seeds or args.seeds)))

    def on_pass(record: dict[str, Any]) -> None:
        if not args.quiet:
            err.print(
                f"{escape(record['restart'])}: sweep {record['sweep']}, search value "
                f"{record['score']:.2f} ({len(record['changed'])} "
                f"state{'' if len(record['changed']) == 1 else 's'} changed)",
                highlight=False,
            )

    with StopFlag() as stop:
        run, backend, results = evaluation_runner(args, evaluations, err, stop)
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
        except Stopped:
            console.print(
                f"[yellow]stopped[/]: the evaluations so far are in {escape(str(evaluations))}; "
                "run the same command again to continue"
            )
            return EXIT_INTERRUPTED
        except EvaluationFailed as exc:
            err.print(
                f"[bold red]error:[/] {escape(str(exc))}; the evaluations so far are in "
                f"{escape(str(evaluations))}",
                highlight=False,
            )
            return EXIT_FAILED
        except ResultsWriteError as exc:  # a full disk: the complete rows are kept
            write_failed(exc, err, "run the same command again to continue from them")
            return EXIT_FAILED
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
        table = value_table(found["fresh"], "On fresh households (not used by the search)")
        table.caption = (
            "the oracle is the best policy on the search households; here each is valued on "
            "households the search never saw, where another restart's end can read higher "
            "(the search's choice is not refitted to them)"
        )
        console.print(table)
    value = found["value"]
    shown = " ".join(filter(None, (num_text(value["mean"]), ci_text(value["ci"]))))
    households = f"{len(fresh)} fresh household" + ("" if len(fresh) == 1 else "s")
    console.print(
        f"oracle ({args.objective}): {shown} on "
        f"{households} (search value {num_text(found['search_value'])}); "
        f"{found['agreement_with_paper']}/16 states as Fig. 7; {found['evaluations']} policies "
        f"evaluated; {escape(str(target))}"
    )
    return 0


def _oracle_table(found: dict[str, Any]) -> Table:
    from minisim.model.spaces import BEHAVIOURS, PAPER_POLICY, STATE_LABELS

    table = Table(title="The oracle's policy beside Fig. 7", box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("state", "oracle", "paper"):
        table.add_column(col, no_wrap=True)
    for s, label in enumerate(STATE_LABELS):
        mine, paper = found["policy"][label], BEHAVIOURS[PAPER_POLICY[s]]
        cell = "[green]✓[/]" if mine == paper else f"[bold]{SHORT_NAMES.get(mine, mine)}[/]"
        table.add_row(label, cell, SHORT_NAMES.get(paper, paper))
    return table
