"""The guides' commands run: every command a guide shows in a fenced ``console`` block (lines
starting with ``$ ``) is run as a user would, from a folder holding the repository's
scenarios and studies, and must succeed. A block that would take minutes names a short variant
in an HTML comment right before it (``<!-- test: CMD; CMD -->``), run in its place."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
GUIDES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
BLOCK = re.compile(r"(?:<!-- test: (?P<variant>.*?) -->\n)?```console\n(?P<body>.*?)```", re.S)


def blocks() -> list[tuple[str, list[str]]]:
    """(where, commands) for every console block of the guides."""
    out = []
    for path in GUIDES:
        text = path.read_text(encoding="utf-8")
        for m in BLOCK.finditer(text):
            line = text[: m.start("body")].count("\n")
            where = f"{path.relative_to(ROOT)}:{line}"
            if m["variant"]:
                commands = [c.strip() for c in m["variant"].split(";") if c.strip()]
            else:
                commands = [ln[2:].strip() for ln in m["body"].splitlines() if ln.startswith("$ ")]
            out.append((where, commands))
    return out


def test_the_guides_have_console_blocks_to_test():
    found = blocks()
    assert len(found) >= 3 and all(commands for _, commands in found), found
    assert any(where.startswith("README.md") for where, _ in found)


@pytest.mark.slow
@pytest.mark.parametrize(("where", "commands"), blocks(), ids=[w for w, _ in blocks()])
def test_every_command_a_guide_shows_runs(where, commands, tmp_path):
    for name in ("scenarios", "studies"):
        (tmp_path / name).symlink_to(ROOT / name)
    (tmp_path / "traces").mkdir()  # where runs write
    env = {**os.environ, "MINISIM_CACHE": "off"}
    for command in commands:
        words = shlex.split(command)
        if words[0] == "minisim":
            words = [sys.executable, "-m", "minisim", *words[1:]]
        p = subprocess.run(
            words, cwd=tmp_path, capture_output=True, text=True, timeout=300, env=env
        )
        assert p.returncode == 0, f"{where}: {command}\n{p.stdout[-2000:]}\n{p.stderr[-2000:]}"


def test_the_command_reference_has_every_command_and_option_with_its_help():
    """docs/cli.md is docs/make_cli.py's output: regenerate it when the parser changes."""
    import argparse

    from minisim.cli.parser import build_parser

    reference = (ROOT / "docs" / "cli.md").read_text(encoding="utf-8")
    parser = build_parser()
    subs = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, sub in subs.choices.items():
        assert f"## minisim {name}\n" in reference, f"{name}: run python docs/make_cli.py"
        section = reference.split(f"## minisim {name}\n", 1)[1].split("\n## ", 1)[0]
        for action in sub._actions:
            if isinstance(action, argparse._HelpAction):
                continue
            for option in action.option_strings:
                assert f"`{option}`" in section, f"{name} {option}: run python docs/make_cli.py"
            help_text = " ".join((action.help or "").split()).replace("|", "\\|")
            assert help_text in section, f"{name} {action.dest}: run python docs/make_cli.py"
