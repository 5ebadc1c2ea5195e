"""Careless and hostile input at the command line, as subprocesses: exit status, one clear
message, no traceback, and nothing changed on disk (the tree is hashed before and after)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim


def _tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def workspace(tmp_path):
    (tmp_path / "sc.toml").write_text(LOCKDOWN.read_text())
    (tmp_path / "notes.mcap").write_text("my notes, not a trace")
    (tmp_path / "folder").mkdir()
    return tmp_path


CASES = [
    # (arguments, words the one message must hold)
    (["run", "sc.toml", "--seed", "٣"], "non-negative integer"),
    (["run", "sc.toml", "--seed", "-1"], "non-negative integer"),
    (["run", "sc.toml", "--out", "sc.toml"], "ends in .mcap"),
    (["run", "sc.toml", "--out", "notes.mcap"], "not a trace written by minisim"),
    (["run", "sc.toml", "--out", "folder"], "ends in .mcap"),
    (["run", "sc.toml", "--out", "notes.mcap/x.mcap"], "not a folder"),
    (["run", "sc.toml", "--set", "model.effects"], "expected KEY=VALUE"),
    (["run", "sc.toml", "--set", "perception.user.miss_rate=2"], "--set perception.user"),
    (["run", "sc.toml", "--set", "duration=1h", "--set", "duration=2h"], "already set"),
    (["run", "sc.toml", "--oracle", "notes.mcap"], "not a usable oracle"),
    (["run", "sc.toml", "--oracle", "none.json"], "no such file"),
    (["evaluate", "sc.toml", "--policy", "papr"], "named policies are paper, hand_rule"),
    (["oracle", "sc.toml", "--start", "papr"], "--start papr"),
    (["evaluate", "sc.toml", "--duration", "30m"], "must be longer"),
    (["run", "missing.toml"], "cannot read the scenario"),
    (["inspect", "folder"], "a folder"),
    (["inspect", "sc.toml"], "sc.toml"),
    (["evaluate", "sc.toml", "--policy", "nap_all_day"], "--policy nap_all_day"),
    (["evaluate", "sc.toml", "--out", "notes.mcap"], "not an evaluation written by minisim"),
    (["oracle", "sc.toml", "--out", "notes.mcap"], "not a folder"),
    (["reproduce", "sc.toml", "--out", "folder", "--readings", "D-99"], "unknown reading"),
    (["sweep", "sc.toml", "--dask", "nowhere"], "--dask"),
]


@pytest.mark.parametrize("args, words", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_message_exit_2_and_nothing_changes(workspace, args, words):
    before = _tree(workspace)
    p = run_minisim(*args, cwd=workspace)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert words in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""
    assert _tree(workspace) == before


def test_rich_markup_in_user_text_is_printed_not_interpreted(workspace):
    text = LOCKDOWN.read_text()
    (workspace / "markup.toml").write_text('name = "[bold]x[/]y[/]"\n' + text)
    p = run_minisim("run", "markup.toml", "--duration", "30m", "--no-trace", cwd=workspace)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    written = list((workspace / "traces").glob("*.summary.json"))
    assert len(written) == 1 and json.loads(written[0].read_text())["scenario"] == "[bold]x[/]y[/]"


def test_a_results_file_with_a_run_twice_is_refused(workspace, tmp_path):
    out = workspace / "rep"
    args = ("reproduce", "sc.toml", "--seeds", 1, "--duration", "30m", "--readings", "default")
    p = run_minisim(*args, "--out", out, cwd=workspace)
    assert p.returncode == 0, p.stderr
    runs = out / "runs.jsonl"
    runs.write_text(runs.read_text() * 2)
    p = run_minisim(*args, "--out", out, "--resume", cwd=workspace)
    assert p.returncode == 2 and "is there twice" in p.stderr, p.stderr
