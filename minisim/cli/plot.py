"""``minisim plot SUMMARY_OR_TRACE``: the whole-run PNG (:mod:`minisim.report.run_plot`), and the
same for ``minisim run --plot``, both through the output policy."""

from __future__ import annotations

import argparse
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.markup import escape

from minisim.cli.common import EXIT_FAILED, UsageError, claim_outputs, os_message


def check_plot(path: Path, *, inputs: Iterable[Path], force: bool, option: str = "--out") -> None:
    """Refuse (a usage error) a plot path the output policy forbids; before any work."""
    from minisim.runner import outputs

    if path.suffix.lower() != ".png":
        raise UsageError(f"{option} {path}: a plot's name ends in .png")
    try:
        outputs.check_output(path, outputs.PLOT, inputs=inputs, force=force, option=option)
    except outputs.OutputError as exc:
        raise UsageError(str(exc)) from None


def write_plot(picture: Any, path: Path, err: Console) -> bool:
    """Draw and save ``picture``; False (with the message printed) if the file cannot be
    written."""
    from minisim.report import run_plot

    try:
        run_plot.save(run_plot.figure(picture), path)
    except OSError as exc:
        err.print(f"[bold red]error:[/] {escape(os_message(exc))}", highlight=False)
        return False
    return True


def cmd_plot(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.report import run_plot
    from minisim.runner import outputs

    if args.source.is_dir():
        from minisim.cli.study import cmd_replot

        if args.out is not None:
            from minisim.studies.robustness import plot

            if not plot.is_study(args.source):  # what the folder is comes first
                raise UsageError(f"{args.source}: {plot.NOT_A_STUDY}")
            raise UsageError("--out: a study's figures go into its folder's figures/")
        return cmd_replot(args.source, console, err, args.quiet)
    out = args.out or outputs.plot_path(args.source)
    check_plot(out, inputs=[args.source], force=args.force)
    with claim_outputs([out]):  # one writer per output
        try:
            picture = run_plot.load(args.source)
        except run_plot.PlotError as exc:
            raise UsageError(str(exc)) from None
        if not write_plot(picture, out, err):
            return EXIT_FAILED
    if not args.quiet:
        console.print(f"plot: {escape(str(out))}")
        if picture.warning:  # drawn from what was readable (and said so in its title): exit 0
            err.print(f"[yellow]warning:[/] {escape(picture.warning)}", highlight=False)
    return 0
