"""What every command shares: exit statuses, the usage error, option types, the stop flag,
scenario loading with the options' overrides, the executor the options choose and the tables of
policy values."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from minisim.cli.stopping import StopFlag
from minisim.units import is_bare_number, parse_duration

if TYPE_CHECKING:  # the scenario loader and rich: imported when used, so ``minisim --help``
    # and a refused option never wait for them
    from collections.abc import Callable

    from rich.console import Console
    from rich.table import Table

EXIT_FAILED = 1


EXIT_USAGE = 2


EXIT_INTERRUPTED = 130


class UsageError(Exception):
    """Bad input from the user: printed as one message, exit status 2."""


def seed_arg(text: str) -> int:
    # ASCII digits only: int() also reads other scripts' digits ("٣" is 3), a seed nobody typed.
    value = int(text) if text.isascii() and text.isdigit() and len(text) <= 20 else -1
    if value < 0 or value >= 2**64:
        raise argparse.ArgumentTypeError(
            f"expected a non-negative integer below 2**64, got {text[:40]!r}"
        )
    return value


def duration_arg(text: str) -> str:
    """Checked here for a clear option error; applied as the scenario override ``duration``.
    An option's value is always text, so a bare number has no unit (in TOML and ``--set`` a
    number counts seconds)."""
    if is_bare_number(text) and float(text) == 0:
        raise argparse.ArgumentTypeError(f"expected a positive duration, got {text!r}")
    if is_bare_number(text):
        n = text.strip()
        raise argparse.ArgumentTypeError(
            f'a duration needs a unit: "{n}s", "{n}h" or "{n}d"? (ms, s, min, h, d), found {text!r}'
        )
    try:
        value = parse_duration(text)
    except ValueError as exc:
        # an option's value is text: "or a number of seconds" (TOML's) does not apply here
        message = str(exc).replace(", or a number of seconds", "")
        raise argparse.ArgumentTypeError(message) from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"expected a positive duration, got {text!r}")
    return text


#: The most of each count an option gives: far above any use, low enough to run, so a typo
#: (``--seeds 100000000000``) is refused at once, not a MemoryError after minutes of planning.
#: A worker is a process of about 200 MB on this machine (``--dask local`` too): the largest
#: two-socket servers have 512 hardware threads, and 512 workers already want 100 GB.
MAX_WORKERS = 512
#: ``reproduce``: a learning run per seed and reading (7 by default), and the report holds every
#: run's row with its figure series (about 0.3 MB each): 1,000 seeds are 2.3 GB of rows and
#: hours of runs, 50 times the paper's 20.
MAX_REPRODUCE_SEEDS = 1_000
#: ``evaluate`` and ``oracle --fresh-seeds``: a fixed policy's household is cheap (about 0.2 s
#: for the five-day house, a few numbers kept): 100,000 households of 2 policies take half a day
#: on 2 cores.
MAX_VALUE_SEEDS = 100_000
#: ``oracle --seeds``: every step of the search evaluates its options on every search household
#: (hundreds of policies per restart), so 1,000 (as a study's ``search_households``) is days.
MAX_SEARCH_SEEDS = 1_000


def add_executor(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--workers",
        type=count_arg(1, MAX_WORKERS),
        help=f"worker processes, local or of --dask local, 1 to {MAX_WORKERS} (default: all cores)",
    )
    parser.add_argument(
        "--dask",
        metavar="local|ADDRESS",
        help='run on Dask: "local" starts a LocalCluster on this machine, tcp://host:8786 '
        "uses a running scheduler",
    )


def add_set(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        dest="sets",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. --set perception.user.miss_rate=0.1 (dotted paths "
        "and values as in a sweep file's [set]; repeatable)",
    )


def count_arg(low: int, high: int) -> Callable[[str], int]:
    """An option's type: an integer from ``low`` to ``high`` (ASCII digits only; a number of
    thousands of digits is refused like any other, not left to int()'s conversion limit)."""

    def parse(text: str) -> int:
        digits = text.isascii() and text.isdigit() and len(text) <= 40
        value = int(text) if digits else None
        if value is None or not low <= value <= high:
            shown = repr(text) if len(text) <= 40 else f"{text[:40]!r}... ({len(text)} characters)"
            raise argparse.ArgumentTypeError(
                f"expected an integer from {low} to {high:,}, got {shown}"
            )
        return value

    return parse


class Overrides(dict):
    """The scenario overrides the options give, and which option gave each (``origin``: the
    loader names it in its messages, e.g. "from --set perception.user.miss_rate=2")."""

    def __init__(self) -> None:
        super().__init__()
        self.origin: dict[str, str] = {}

    def add(self, key: str, value: object, option: str) -> None:
        if key in self:
            raise UsageError(f"{option}: {key} is already set by {self.origin[key]}")
        self[key] = value
        self.origin[key] = option


def option_overrides(args: argparse.Namespace) -> Overrides:
    """The scenario overrides of the options: ``--duration`` then every ``--set``."""
    from minisim.scenario import ScenarioError, parse_set

    overrides = Overrides()
    if getattr(args, "duration", None):
        overrides.add("duration", args.duration, f"--duration {args.duration}")
    for text in args.sets:
        try:
            key, value = parse_set(text)
        except ScenarioError as exc:
            raise UsageError(str(exc)) from None
        overrides.add(key, value, f"--set {text}")
    return overrides


def load_checked(path: Path, overrides: Overrides) -> Any:
    from minisim.scenario import ScenarioError, load_scenario

    try:
        scenario = load_scenario(path, overrides, origin=dict(overrides.origin), own_values=True)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    except OSError as exc:
        raise UsageError(f"{path}: cannot read the scenario: {exc.strerror}") from None
    for warning in scenario.warnings:  # runnable, but probably not what was meant
        print(f"{path}: warning: {warning}", file=sys.stderr)
    return scenario


LEGEND = (
    "✓: the paper's Fig. 7 action; tie: no single best action (e.g. never learnt). "
    "game = play_game, talk = talk_alone, chat = talk_with_user, search = "
    "search_information, music = turn_on_music"
)


def num_text(x: float | None) -> str:
    return "–" if x is None else f"{x:.1f}"


def os_message(exc: OSError) -> str:
    where = f"{exc.filename}: " if exc.filename else ""
    return f"{where}{exc.strerror or exc}"


def claim_outputs(paths: list[Path | None], option: str = "--out") -> Any:
    """The claim of every output of ``paths`` (:func:`minisim.runner.outputs.claim`, held in a
    ``with`` block), or a usage error when another minisim run is writing one of them."""
    from minisim.runner import outputs

    try:
        return outputs.claim(paths, option=option)
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None


def check_executor(args: argparse.Namespace) -> None:
    if args.dask not in (None, "local") and args.workers is not None:
        raise UsageError("--workers sets local workers; a running Dask cluster has its own")
    if args.dask not in (None, "local") and not _scheduler_address(args.dask):
        raise UsageError(
            f'--dask: expected "local" or a scheduler address such as '
            f"tcp://host:8786, got {args.dask!r}"
        )


def _scheduler_address(text: str) -> bool:
    """Whether ``text`` reads as a Dask scheduler's address, ``tcp://host:port`` (or tls://,
    ucx://, ws://, wss://; a host name, an IPv4 address or a bracketed IPv6 one; a port from 1 to
    65535): anything else would fail inside distributed, with its traceback, or wait 30 s."""
    import re

    match = re.fullmatch(
        r"(?:tcp|tls|ucx|ws|wss)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})", text
    )
    return match is not None and 1 <= int(match[2]) <= 65535


def run_plan(
    args: argparse.Namespace, title: str, tasks: list[Any], path: Path, err: Console
) -> tuple[Any, list[dict[str, Any]]]:
    """Run ``tasks`` on the executor the options choose, appending rows to ``path`` (resumable),
    with a progress bar. Returns (outcome, every row in the file), or (None, []) when the
    executor was lost (the rows written are kept)."""
    from minisim.runner import backends as bk
    from minisim.runner import results as rf

    keys = [t.key for t in tasks]
    try:
        kept, _ = rf.ResultsFile.check(path, keys, resume=args.resume)
    except rf.ResultsError as exc:
        raise UsageError(str(exc)) from None
    todo = len(keys) - len({r["run"] for r in kept})
    try:
        with StopFlag() as stop:
            outcome = plan_with_progress(args, title, tasks, path, todo, stop, err)
    except bk.BackendLost as exc:
        from rich.markup import escape

        err.print(
            f"[bold red]error:[/] {escape(str(exc))}; the rows written are kept: rerun with "
            "--resume",
            highlight=False,
        )
        return None, []
    except rf.ResultsWriteError as exc:  # a full disk: the complete rows are kept
        write_failed(exc, err)
        return None, []
    rows, _ = rf.read_rows(path)
    return outcome, rows


def make_backend(args: argparse.Namespace, todo: int, err: Console | None = None) -> Any:
    """The executor's backend the options choose; ``err`` hears, unless ``--quiet``, that the
    first pool after an install or an update compiles the simulation loop (half a minute in
    which nothing else moves)."""
    from minisim.runner import backends as bk

    if args.dask is None or todo == 0:  # a pool starts no process until it has work
        if err is not None and todo and not getattr(args, "quiet", False):
            from minisim.sim.kernel.freshness import compiled

            if compiled() is False:
                err.print(
                    "[dim]compiling the simulation loop (once after an install or an update, "
                    "about half a minute)…[/dim]"
                )
        return bk.ProcessBackend(max(1, min(args.workers or bk.default_workers(), todo)))
    from minisim.cli.stopping import interrupted

    try:
        backend = bk.DaskBackend(None if args.dask == "local" else args.dask, args.workers)
    except ImportError:
        raise UsageError("--dask needs Dask: pip install 'minisim[dask]'") from None
    except (OSError, TimeoutError) as exc:
        if interrupted():
            raise KeyboardInterrupt from None
        raise UsageError(f"--dask {args.dask}: cannot reach the cluster: {exc}") from None
    except Exception:
        if interrupted():  # a Ctrl-C while the cluster started, reworded by distributed
            raise KeyboardInterrupt from None
        raise
    return backend


def progress_bar(err: Console, quiet: bool, counts: str) -> Any:
    """The progress bar of every long command: description, bar, done/total, ``counts`` (a
    rich format of the task's fields), elapsed, ETA. Disabled with --quiet and when stderr is
    no terminal (a log file, a pipe), where it would leave only empty lines."""
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    columns = (
        TextColumn("[bold]{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn(counts),
        TimeElapsedColumn(),
        TextColumn("ETA"),
        TimeRemainingColumn(),
    )
    return Progress(*columns, console=err, transient=True, disable=quiet or not err.is_terminal)


def plan_with_progress(
    args: argparse.Namespace,
    title: str,
    tasks: list[Any],
    path: Path,
    todo: int,
    stop: StopFlag,
    err: Console,
) -> Any:
    from minisim.runner import executor as ex
    from minisim.runner import results as rf

    keys = [t.key for t in tasks]
    with progress_bar(err, args.quiet, "runs, {task.fields[failed]} failed") as bar:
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

        backend = make_backend(args, todo, err)  # before the file: a cluster error writes nothing
        try:
            results = rf.ResultsFile.open(path, keys, resume=args.resume)
        except (rf.ResultsError, OSError) as exc:
            backend.close()
            if isinstance(exc, OSError):
                raise UsageError(f"{path}: cannot write the results: {exc.strerror}") from None
            raise UsageError(str(exc)) from None
        said_dropped(results, err)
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


def said_dropped(results: Any, err: Console) -> None:
    """One line when opening ``results`` cut off a half-written last line (a crash's)."""
    if results.dropped:
        from rich.markup import escape

        err.print(
            f"[yellow]{escape(str(results.path))}: dropped a half-written last line[/] "
            f"({results.dropped} bytes)",
            highlight=False,
        )


def write_failed(
    exc: Any, err: Console, advice: str = "rerun with --resume to continue from them"
) -> None:
    """The one line of a row that could not be appended (:class:`ResultsWriteError`)."""
    from rich.markup import escape

    err.print(f"[bold red]error:[/] {escape(exc.message(advice))}", highlight=False)


def policy_specs(
    specs: list[str], model: Any, option: str = "--policy"
) -> list[tuple[str, tuple[int, ...]]]:
    """``--policy`` values as (label, policy): a name, a policy file or SUMMARY.json#learner."""
    from minisim.model import policies

    out = []
    for spec in specs:
        try:
            if spec in policies.NAMED:
                out.append((spec, policies.named(spec, model)))
            else:
                policy, label = policies.from_file(spec)
                out.append((label, policy))
        except policies.PolicyError as exc:
            raise UsageError(f"{option} {spec}: {exc}") from None
    labels = [label for label, _ in out]
    for i, label in enumerate(labels):
        if labels.count(label) > 1:
            out[i] = (f"{label} ({i + 1})", out[i][1])
    return out


def evaluation_runner(
    args: argparse.Namespace, path: Path, err: Console, stop: StopFlag, on_row: Any = None
) -> tuple[Callable[[list], list], Any, Any]:
    """``run(tasks) -> rows`` on the executor the options choose, appending to ``path`` (the
    caller closes the returned backend and results file); ``on_row`` is told each row written
    (a progress bar)."""
    from minisim.runner import executor as ex
    from minisim.runner import results as rf

    backend = make_backend(args, 2, err)
    try:
        results = rf.ResultsFile.open(path, None, resume=True)
    except (rf.ResultsError, OSError) as exc:
        backend.close()
        if isinstance(exc, OSError):
            raise UsageError(f"{path}: cannot write the evaluations: {exc.strerror}") from None
        raise UsageError(str(exc)) from None  # (it names the file)
    said_dropped(results, err)

    run = ex.rows_runner(
        results,
        backend,
        should_stop=stop,
        should_abandon=lambda: stop.count >= 2,
        on_row=on_row,
    )
    return run, backend, results


def value_table(rows: list[dict[str, Any]], title: str) -> Table:
    from rich import box
    from rich.markup import escape
    from rich.table import Table

    reference = rows[0]["label"] if rows else ""
    table = Table(title=title, box=box.SIMPLE_HEAD, pad_edge=False)
    for col in ("policy", "value [95 % CI]", f"Δ vs {reference} [paired CI]", "reward/h", "fail"):
        table.add_column(col, justify="left" if col == "policy" else "right", no_wrap=True)
    for row in rows:
        w, d = row["wellbeing"], row["vs_reference"]
        failed = row["failure_share"]["mean"]
        table.add_row(
            escape(row["label"]),
            f"{num_text(w['mean'])} {ci_text(w['ci'])}",
            "–" if row is rows[0] else f"{num_text(d['mean'])} {ci_text(d['paired_ci'])}",
            num_text(row["reward_per_hour"]["mean"]),
            "–" if failed is None else f"{failed:.0%}",
        )
    return table


def ci_text(ci: list[float | None]) -> str:
    low, high = ci
    return "" if low is None else f"[{low:.1f}, {high:.1f}]"


def named_in_utf8(path: Path, encoding: str) -> bool:
    """Whether ``path`` is its UTF-8 bytes on disk under the file-name ``encoding``: False where
    the encoding cannot hold it, holds it as other bytes, or the text carries bytes a locale
    could not decode (surrogates: a scenario named after a file name so decoded)."""
    text = str(path)
    try:
        return text.encode(encoding, "surrogateescape") == text.encode("utf-8")
    except UnicodeEncodeError:
        return False


def default_out(path: Path, source: object, name: str) -> Path:
    """``path``, a default output named after ``name`` (a scenario's, a study's...), refused
    before anything runs (a usage error) where the file-name encoding would not write it as
    its UTF-8 bytes (``LANG=C``: issue 28); ``--out`` names it otherwise."""
    encoding = sys.getfilesystemencoding()
    if not named_in_utf8(path, encoding):
        raise UsageError(
            f"{source}: name: the default output {ascii(str(path))} of the name {ascii(name)} "
            f"cannot be written in UTF-8 under this system's file-name encoding ({encoding}): "
            "choose one with --out, or run it under a UTF-8 locale (LANG=C.UTF-8)"
        )
    return path
