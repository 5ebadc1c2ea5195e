"""Careless and hostile input at the command line, as subprocesses: exit status, one clear
message, no traceback, and nothing changed on disk (the tree is hashed before and after)."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim

SWEEP = LOCKDOWN.parent / "sweeps" / "household-routines.toml"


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
    (tmp_path / "loop1.mcap").symlink_to("loop2.mcap")  # a link loop, as a careless user makes
    from mcap.writer import Writer

    for name, library in (("foreign.mcap", "another tool 1.0"), ("hollow.mcap", "minisim 0")):
        with (tmp_path / name).open("wb") as f:
            writer = Writer(f)
            writer.start(profile="", library=library)
            writer.finish()
    (tmp_path / "loop2.mcap").symlink_to("loop1.mcap")
    (tmp_path / "folder").mkdir()
    (tmp_path / "empty.mcap").write_bytes(b"")  # a run killed before it wrote a byte
    (tmp_path / "empty.json").write_text("{}")
    (tmp_path / "summary.json").write_text('{"scenario": "x", "learners": {}}')
    (tmp_path / "run.summary.json").write_text('{"learners": {"q_learning": {"policy": 1}}}')
    from minisim.model import policies
    from minisim.model.spaces import PAPER_POLICY

    paper = policies.to_table(PAPER_POLICY)
    (tmp_path / "novalue.json").write_text(
        json.dumps({"policy": paper, "restarts": [], "value": []})
    )
    return tmp_path


CASES = [
    # (arguments, words the one message must hold)
    (["run", "sc.toml", "--seed", "٣"], "non-negative integer"),
    (["run", "sc.toml", "--seed", "-1"], "non-negative integer"),
    (["run", "sc.toml", "--seed", str(2**64)], "below 2**64"),
    (["run", "sc.toml", "--seed", "9" * 5000], "below 2**64"),
    (["run", "sc.toml", "--out", "sc.toml"], "ends in .mcap"),
    (["run", "sc.toml", "--out", "notes.mcap"], "not a trace written by minisim"),
    (["run", "sc.toml", "--out", "folder"], "ends in .mcap"),
    (["run", "sc.toml", "--no-trace", "--out", "r.summary.json"], "--out r.mcap writes r.summary"),
    (["run", "sc.toml", "--out", "notes.mcap/x.mcap"], "not a folder"),
    (["run", "sc.toml", "--set", "model.effects"], "expected KEY=VALUE"),
    (["run", "sc.toml", "--duration", "5"], 'needs a unit: "5s", "5h" or "5d"?'),
    (["run", "sc.toml", "--set", "perception.user.miss_rate=2"], "--set perception.user"),
    (["run", "sc.toml", "--set", "duration=1h", "--set", "duration=2h"], "already set"),
    (["run", "sc.toml", "--oracle", "notes.mcap"], "not a usable oracle"),
    (["run", "sc.toml", "--oracle", "none.json"], "no such file"),
    (["run", "sc.toml", "--oracle", "."], "--oracle .: not a regular file (a folder or a device)"),
    (["run", "sc.toml", "--oracle", "/dev/zero"], "not a regular file"),
    (["evaluate", "sc.toml", "--policy", "papr"], 'did you mean "paper"? named policies are'),
    (["evaluate", "sc.toml", "--policy", "run.summary.json"], "learner: run.summary.json#q_"),
    (["oracle", "sc.toml", "--start", "papr"], "--start papr"),
    (["oracle", "sc.toml", "--random-starts", "-1"], "expected an integer from 0 to 100"),
    (["evaluate", "sc.toml", "--duration", "30m"], "must be longer"),
    (["run", "missing.toml"], "cannot read the scenario"),
    (["inspect", "folder"], "a folder"),
    (["inspect", "sc.toml"], "sc.toml"),
    (["evaluate", "sc.toml", "--policy", "nap_all_day"], "--policy nap_all_day"),
    (["evaluate", "sc.toml", "--out", "notes.mcap"], "not an evaluation written by minisim"),
    (["oracle", "sc.toml", "--out", "notes.mcap"], "not a folder"),
    (["reproduce", "sc.toml", "--out", "folder", "--readings", "D-99"], "unknown reading"),
    (["reproduce", "sc.toml", "--readings", "default", "default"], "'default' listed twice"),
    (["sweep", "sc.toml", "--dask", "nowhere"], "--dask"),
    # an address distributed would refuse with a traceback (no port), or wait 30 s for
    (["oracle", "sc.toml", "--out", "o", "--dask", "tcp://myhost"], 'expected "local" or a'),
    (["calibrate", "cal.toml", "--out", "c", "--dask", "tcp://h:99999"], "tcp://host:8786"),
    # class 8: an --oracle file of the wrong shape (an empty object, a run's summary)
    (["run", "sc.toml", "--oracle", "empty.json"], "not a usable oracle of minisim oracle"),
    (["run", "sc.toml", "--oracle", "summary.json"], "no oracle 'policy' table"),
    (["run", "sc.toml", "--oracle", "novalue.json"], "the search found no value"),
    # class 15: the right status in the right words
    (["recover", "/dev/zero"], "/dev/zero: not a regular file (a folder or a device)"),
    (["recover", "folder"], "folder: not a regular file (a folder or a device)"),
    (["recover", "none.part"], "none.part: no such file"),
    (["inspect", "loop1.mcap"], "loop1.mcap: a broken link (to nothing, or a loop)"),
    (["plot", "loop1.mcap"], "loop1.mcap: a broken link (to nothing, or a loop)"),
    (["inspect", "foreign.mcap"], "foreign.mcap: an MCAP file that minisim did not write"),
    (["inspect", "hollow.mcap"], "hollow.mcap: an MCAP file with no messages and no run's"),
    (["recover", "empty.mcap"], "empty.mcap: an empty file: nothing to recover"),
    (["inspect", "empty.mcap"], "empty.mcap: an empty file, not an MCAP trace"),
    (["inspect", "summary.json"], "summary.json: a JSON file, not an MCAP trace (a run's summary?"),
    (["plot", "empty.mcap"], "empty.mcap: an empty file; plot takes"),
    (["plot", "folder", "--out", "x.png"], "folder: a folder, not a study's"),
    (["sweep", str(SWEEP), "--out", "notes.mcap"], "--out notes.mcap: not a folder"),
]


@pytest.mark.slow
@pytest.mark.parametrize("args, words", CASES, ids=[" ".join(a) for a, _ in CASES])
def test_bad_input_is_one_message_exit_2_and_nothing_changes(workspace, args, words):
    before = _tree(workspace)
    p = run_minisim(*args, cwd=workspace)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert words in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and p.stdout == ""
    assert _tree(workspace) == before


@pytest.mark.slow
def test_rich_markup_in_user_text_is_printed_not_interpreted(workspace):
    text = LOCKDOWN.read_text()
    (workspace / "markup.toml").write_text('name = "[bold]x[/]y[/]"\n' + text)
    p = run_minisim("run", "markup.toml", "--duration", "30m", "--no-trace", cwd=workspace)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    written = list((workspace / "traces").glob("*.summary.json"))
    assert len(written) == 1 and json.loads(written[0].read_text())["scenario"] == "[bold]x[/]y[/]"


@pytest.mark.slow
def test_a_results_file_with_a_run_twice_is_refused(workspace, tmp_path):
    out = workspace / "rep"
    args = ("reproduce", "sc.toml", "--seeds", 1, "--duration", "30m", "--readings", "default")
    p = run_minisim(*args, "--out", out, cwd=workspace)
    assert p.returncode == 0, p.stderr
    runs = out / "runs.jsonl"
    runs.write_text(runs.read_text() * 2)
    p = run_minisim(*args, "--out", out, "--resume", cwd=workspace)
    assert p.returncode == 2 and "is there twice" in p.stderr, p.stderr


BOUNDS = [
    # (what the file says, the key, words of the message): values that used to crash a run
    ("[perception.user]\nmiss_rate = 1e-320", "perception.user.miss_rate", "at least 1e-09"),
    ("[perception.music]\nfalse_rate = 5e-324", "perception.music.false_rate", "at least 1e-09"),
    ("[model.drives.boredom]\ndrift = 1e308", "model.drives.boredom.drift", "at most 1e+09"),
    ("[learners.q_learning]\nq_init = 1e308", "learners.q_learning.q_init", "at most 1e+09"),
    ("[learners.dyna_q_plus]\nplanning_steps = 9223372036854775807", "planning_steps", "<= 10000"),
    ('[trace]\nqtable_every = "1ms"', "trace.qtable_every", "at least 1s"),
    ('duration = "1e308s"', "duration", ""),
    ('duration = "4000d"', "duration", "at most 3650 days"),
    ("start = 1900-01-01T00:00:00", "start", "1970..2200"),
    (
        '[model.behaviours.wait]\nduration = { dist = "lognormal", median = "10s", sigma = 300 }',
        "model.behaviours.wait.duration.sigma",
        "[0, 5]",
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("text, key, words", BOUNDS, ids=[k for _, k, _ in BOUNDS])
def test_values_that_would_crash_a_run_are_refused_before_it(workspace, text, key, words):
    bad = workspace / "bad.toml"
    bad.write_text(f'extends = "sc.toml"\n{text}\n')
    before = _tree(workspace)
    p = run_minisim("run", "bad.toml", "--quiet", cwd=workspace)
    assert p.returncode == 2, p.stderr
    assert key in p.stderr and words in p.stderr and "Traceback" not in p.stderr, p.stderr
    assert _tree(workspace) == before


@pytest.mark.slow
@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("x = " + "9" * 5000, "a number too long to read"),
        ("duration = " + "9" * 320, "an integer of 320 digits"),
        ("[perception.user]\nmiss_rate = " + "9" * 400, "an integer of 400 digits"),
    ],
    ids=["5000 digits", "duration", "rate"],
)
def test_huge_integers_are_one_message_not_a_traceback(workspace, text, words):
    (workspace / "huge.toml").write_text(text + "\n")
    p = run_minisim("run", "huge.toml", "--no-trace", cwd=workspace)
    assert p.returncode == 2 and words in p.stderr, p.stderr
    assert "Traceback" not in p.stderr


@pytest.mark.slow
def test_standard_output_closed_full_or_cut_short(workspace):
    """| head is no error (exit 0, nothing on stderr); a closed stdout is written nowhere; a
    full one is one line and exit 1 — never a traceback."""
    import subprocess
    import sys

    run = [sys.executable, "-m", "minisim", "run", "sc.toml", "--duration", "1h", "--no-trace"]
    head = subprocess.run(
        ["bash", "-c", "set -o pipefail; " + " ".join(run) + " | head -1"],
        cwd=workspace,
        capture_output=True,
        text=True,
    )
    assert head.returncode == 0 and head.stderr == "", head.stderr
    closed = subprocess.run(
        ["bash", "-c", " ".join(run) + " >&-"], cwd=workspace, capture_output=True, text=True
    )
    assert closed.returncode == 0 and "Traceback" not in closed.stderr, closed.stderr
    full = subprocess.run(
        ["bash", "-c", " ".join(run) + " > /dev/full"],
        cwd=workspace,
        capture_output=True,
        text=True,
    )
    assert full.returncode == 1 and "Traceback" not in full.stderr
    assert "cannot write to standard output" in full.stderr


@pytest.mark.slow
def test_plots_write_nothing_under_home_and_a_chosen_mplconfigdir_is_kept(workspace, tmp_path):
    """Class 14: matplotlib's config and font cache stay out of $HOME (a folder of minisim's
    in the temporary directory), unless the user set MPLCONFIGDIR, which is then used."""
    import os
    import subprocess
    import sys

    p = run_minisim("run", "sc.toml", "--duration", "2h", "--no-trace", cwd=workspace)
    assert p.returncode == 0, p.stderr
    (summary,) = (workspace / "traces").glob("*.summary.json")
    home, chosen = tmp_path / "home", tmp_path / "mine"
    home.mkdir()
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in ("MPLCONFIGDIR", "XDG_CONFIG_HOME", "XDG_CACHE_HOME")
    }
    for extra, picture in (({}, "a.png"), ({"MPLCONFIGDIR": str(chosen)}, "b.png")):
        done = subprocess.run(
            [
                sys.executable,
                "-m",
                "minisim",
                "plot",
                str(summary),
                "--out",
                str(workspace / picture),
            ],
            cwd=workspace,
            env={**env, "HOME": str(home), **extra},
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert done.returncode == 0, done.stderr
        assert (workspace / picture).stat().st_size > 0
    assert list(home.rglob("*")) == []
    assert any(chosen.glob("fontlist-*.json"))
