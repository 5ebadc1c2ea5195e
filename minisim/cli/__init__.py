"""The command line: ``minisim run SCENARIO``, ``sweep FILE`` and the rest (argparse + rich).

Bad input (a scenario error, a bad option) is one clear message on stderr and exit status 2, with
nothing written; a file that cannot be written (a full disk) is one message naming it and exit
status 1. Ctrl-C (or SIGTERM) stops the run at the next slice of simulated time, writes the
summary with ``"interrupted": true`` and exits 130; a sweep stops after the runs in progress (a
second Ctrl-C abandons them), keeps every row written and exits 130, resumable.
"""

from __future__ import annotations

import os
import sys

from minisim.cli.common import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE, UsageError
from minisim.cli.parser import build_parser
from minisim.cli.stopping import interrupted, watch_interrupts

__all__ = ["EXIT_FAILED", "EXIT_INTERRUPTED", "EXIT_USAGE", "UsageError", "build_parser", "main"]


#: How wide a table may be when the output is no terminal (a pipe, a log file).
LOG_WIDTH = 200

#: Each command's module and function, imported when the command runs: ``minisim --help``
#: and a refused option import none of the simulator.
COMMANDS = {
    "run": ("run", "cmd_run"),
    "recover": ("run", "cmd_recover"),
    "inspect": ("run", "cmd_inspect"),
    "plot": ("plot", "cmd_plot"),
    "reproduce": ("plans", "cmd_reproduce"),
    "sweep": ("plans", "cmd_sweep"),
    "study": ("study", "cmd_study"),
    "schedule": ("schedule", "cmd_schedule"),
    "evaluate": ("values", "cmd_evaluate"),
    "oracle": ("values", "cmd_oracle"),
    "calibrate": ("calibrate", "cmd_calibrate"),
}


def command(name: str):
    """The function of command ``name`` (its module imported now)."""
    import importlib

    module, function = COMMANDS[name]
    return getattr(importlib.import_module(f"minisim.cli.{module}"), function)


def _quiet_stdout() -> None:
    """From here on, standard output goes nowhere (it was closed, or its reader left)."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, sys.stdout.fileno())
    except (AttributeError, OSError, ValueError):
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - for the rest of the process
    finally:
        os.close(devnull)


def _matplotlib_config() -> None:
    """Keep matplotlib's config and font cache out of the user's home (issue 28: a command
    writes only into its output folder): a folder of minisim's in the system's temporary
    directory, one per user and kept between commands (the font cache takes a second to
    build), unless the user chose one (``MPLCONFIGDIR``). Worker processes inherit it."""
    if os.environ.get("MPLCONFIGDIR"):
        return
    import stat
    import tempfile

    uid = os.getuid() if hasattr(os, "getuid") else 0
    folder = os.path.join(tempfile.gettempdir(), f"minisim-matplotlib-{uid}")
    try:
        os.makedirs(folder, mode=0o700, exist_ok=True)
        found = os.lstat(folder)
        if not stat.S_ISDIR(found.st_mode) or (hasattr(os, "getuid") and found.st_uid != uid):
            raise PermissionError(folder)  # someone else's: not ours to write in
    except OSError:
        folder = tempfile.mkdtemp(prefix="minisim-matplotlib-")
    os.environ["MPLCONFIGDIR"] = folder


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``minisim`` console script; returns the exit status."""
    with watch_interrupts():
        return _main(argv)


def _main(argv: list[str] | None) -> int:
    for name in ("stdout", "stderr"):  # started with a stream closed (>&-): write nowhere
        if getattr(sys, name) is None:
            setattr(sys, name, open(os.devnull, "w"))  # noqa: SIM115
    try:
        # argparse first: --help and a bad option need neither rich nor any command module
        args = build_parser().parse_args(argv)
        from rich.console import Console
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return EXIT_INTERRUPTED
    # soft_wrap: a message is one line however narrow the terminal or pipe (grep-able). The
    # tables fit the terminal; into a pipe or a log file rich would lay them out in 80
    # columns and cut long cells short ("23.1 [22.5, 23…"): there they may take up to
    # LOG_WIDTH (COLUMNS, when set, still rules).
    wide = not sys.stdout.isatty() and "COLUMNS" not in os.environ

    class _Console(Console):
        def on_broken_pipe(self) -> None:  # rich would exit 1: let main stop quietly instead
            raise BrokenPipeError

    _matplotlib_config()
    console = _Console(soft_wrap=True, width=LOG_WIDTH if wide else None)
    err = Console(stderr=True, soft_wrap=True)
    try:
        if os.environ.get("MINISIM_ENGINE"):  # checked before any work: nothing is written
            from minisim.runner.engine import variable_error

            if (problem := variable_error()) is not None:
                raise UsageError(problem)
        status = command(args.command)(args, console, err)
        if status == 0 and interrupted():  # a Ctrl-C that Python swallowed (watch_interrupts)
            raise KeyboardInterrupt
        return status
    except BrokenPipeError:
        # `minisim ... | head`: the reader has what it wanted; like any Unix tool, stop quietly
        _quiet_stdout()
        return 0
    except OSError as exc:
        if exc.filename is not None:
            # A file's error its command did not word (a full disk while it writes its report,
            # say): still one line naming the file; every file is written whole or not at all.
            from rich.markup import escape

            from minisim.cli.common import os_message

            err.print(f"[bold red]error:[/] {escape(os_message(exc))}", highlight=False)
            return EXIT_FAILED
        # standard output itself failed (a full disk, /dev/full): every file is written whole
        _quiet_stdout()
        sys.stderr.write(f"error: cannot write to standard output: {exc.strerror or exc}\n")
        return EXIT_FAILED
    except UsageError as exc:
        from rich.markup import escape

        err.print(f"[bold red]error:[/] {escape(str(exc))}", highlight=False)
        return EXIT_USAGE
    except KeyboardInterrupt:
        # Outside a command's own stop handling: before its runs, or while it draws its
        # figures after them. Every output is written whole or not at all (runner.outputs).
        again = {
            "reproduce": "; the same command with --resume finishes it",
            "sweep": "; the same command with --resume finishes it",
            "study": "; the same command finishes it",
            "calibrate": "; the same command finishes it",
        }.get(getattr(args, "command", None) or "", "")
        err.print(
            "[yellow]interrupted[/]: every file written so far is whole, none half-written" + again
        )
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
