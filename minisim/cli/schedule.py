"""``minisim schedule SCENARIO``: who is home when, day by day, before any run
(:mod:`minisim.report.schedule`)."""

from __future__ import annotations

import argparse

from rich import box
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from minisim.cli.common import EXIT_FAILED, load_checked, option_overrides, os_message
from minisim.units import format_duration


def cmd_schedule(args: argparse.Namespace, console: Console, err: Console) -> int:
    from minisim.cli.plot import check_plot
    from minisim.model.config import for_seed
    from minisim.report import schedule

    # the household this seed gives, from the day it starts (D-30)
    scenario = for_seed(load_checked(args.scenario, option_overrides(args)), args.seed)
    if args.plot is not None:
        check_plot(args.plot, inputs=[args.scenario], force=args.force, option="--plot")
    found = schedule.presence(scenario, args.seed, args.days)
    run_days = scenario.duration_ms / 86_400_000
    if args.days > run_days and not args.quiet:  # drawn as the routine goes on, but not lived
        err.print(
            f"note: a run of this scenario lives {format_duration(scenario.duration_ms)}; the "
            f"days after that are the routine going on, not part of the run",
            highlight=False,
        )
    if not args.quiet:
        table = Table(
            title=f"{escape(scenario.name or str(args.scenario))}: who is home (seed {args.seed}, "
            f"from {scenario.start:%a %Y-%m-%d %H:%M}, {args.days} days)",
            box=box.SIMPLE_HEAD,
            pad_edge=False,
        )
        table.add_column("date")
        for name in found:
            table.add_column(escape(name))
        for row in schedule.rows(scenario, found, args.days):
            table.add_row(*map(escape, row))
        console.print(table)
        if not found:
            console.print("nobody lives here: the robot is alone")
        hours = schedule.hours_home(found)
        if hours:
            console.print(
                "hours home: "
                + ", ".join(
                    f"{escape(n)} {h:.1f} h ({h / args.days:.1f} h a day)" for n, h in hours.items()
                )
            )
    if args.plot is not None:
        from minisim.runner import outputs

        try:
            fig = schedule.figure(scenario, found, args.days, args.seed)
            outputs.write_figure(fig, args.plot, dpi=100, metadata={"Software": "minisim"})
        except OSError as exc:
            err.print(f"[bold red]error:[/] {escape(os_message(exc))}", highlight=False)
            return EXIT_FAILED
        if not args.quiet:
            console.print(f"plot: {escape(str(args.plot))}")
    return 0
