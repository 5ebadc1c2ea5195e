#!/usr/bin/env python3
"""Write docs/cli.md, the command reference, from the command line's own parser.

    python docs/make_cli.py [OUT.md]   (default: docs/cli.md beside it)

Generated so the reference cannot drift from the code: tests/test_docs.py checks that every
command and option the parser has is in the shipped file, with its help text.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from minisim.cli.parser import build_parser

GUIDES = {
    "run": "running.md",
    "plot": "running.md",
    "recover": "../traces/README.md",
    "inspect": "../traces/README.md",
    "reproduce": "reproduction.md",
    "calibrate": "reproduction.md",
    "study": "studies.md",
    "schedule": "../scenarios/README.md",
    "sweep": "sweeps.md",
    "evaluate": "ground-truth.md",
    "oracle": "ground-truth.md",
}


def _cell(text: str) -> str:
    return " ".join(text.split()).replace("|", "\\|")


def _subparsers(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def _helps(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def markdown() -> str:
    parser = build_parser()
    subs, helps = _subparsers(parser), _helps(parser)
    out = [
        "# Command reference",
        "",
        "Generated from the parser by `python docs/make_cli.py`; every command also says this "
        "with `--help`. Bad input is one located message and exit status 2, nothing written; "
        "a file that cannot be written (a full disk) is one message naming it and exit status "
        "1, every complete piece kept; Ctrl-C (or SIGTERM) stops with every finished piece kept "
        "and exits 130. `minisim --version` prints the version.",
        "",
        "| command | what |",
        "|---|---|",
    ]
    out += [f"| [`minisim {n}`](#minisim-{n}) | {_cell(helps.get(n, ''))} |" for n in subs]
    for name, sub in subs.items():
        out += ["", f"## minisim {name}", ""]
        out += [_cell(sub.description or helps.get(name, "")), ""]
        if name in GUIDES:
            out += [f"Guide: [{GUIDES[name]}]({GUIDES[name]}).", ""]
        usage = " ".join(sub.format_usage().removeprefix("usage: ").split())
        out += ["```", usage, "```", ""]
        rows = []
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            if action.option_strings:
                what = ", ".join(f"`{o}`" for o in action.option_strings)
                if action.nargs != 0:
                    what += f" `{action.metavar or action.dest.upper()}`"
            else:
                what = f"`{action.metavar or action.dest.upper()}`"
            default = action.default
            shown = (
                ""
                if default in (None, False, [], argparse.SUPPRESS)
                or action.nargs == 0
                or "(default" in (action.help or "")  # the help says it already
                else f" (default: `{default}`)"
            )
            rows.append(f"| {_cell(what)} | {_cell(action.help or '')}{shown} |")
        out += ["| argument | meaning |", "|---|---|", *rows]
    return "\n".join(out) + "\n"


def main() -> int:
    """Write docs/cli.md (or the path given); ``--check``: exit 1 if it is not up to date."""
    args = sys.argv[1:]
    target = Path(__file__).with_name("cli.md")
    if args == ["--check"]:
        current = target.read_text(encoding="utf-8") if target.exists() else ""
        if current != markdown():
            print(f"{target} is out of date: run python docs/make_cli.py", file=sys.stderr)
            return 1
        return 0
    if len(args) > 1 or (args and args[0].startswith("-")):
        print("usage: python docs/make_cli.py [OUT.md | --check]", file=sys.stderr)
        return 2
    (Path(args[0]) if args else target).write_text(markdown(), encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
