"""Hostile outputs (issue 28): two commands writing one output (class 9).

One writer per output: a command claims every file it writes (an exclusive ``flock`` on a hidden
lock file beside it) for its whole life, so a second command on the same output is refused at
its start with one line (exit status 2, nothing written), and a killed command's claim dies with
it. A folder of the user's own files is refused as an output folder too.

Real files and real runs throughout; test_hostile_full_disk.py has the full disks (class 12).
"""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim
from hostile_helpers import _names, _one_line
from mcap.reader import make_reader

from minisim.cli import main
from minisim.runner import outputs


@contextlib.contextmanager
def held_elsewhere(path: Path):
    """``path`` claimed as another process claims it: its lock file open on a descriptor of its
    own, under an exclusive flock (what :func:`outputs.claim` leaves in a process)."""
    lock = outputs.lock_path(path)
    fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        yield
    finally:
        os.close(fd)
        lock.unlink(missing_ok=True)


# --------------------------------------------------------------------------------------------
# Class 9: one writer per output


def test_a_claim_excludes_others_is_reentrant_and_leaves_no_lock_file(tmp_path):
    out = tmp_path / "x.mcap"
    lock = outputs.lock_path(out)
    assert lock == tmp_path / ".x.mcap.lock"
    claim = outputs.claim([out, None])
    assert lock.is_file()
    # Another open file description (another process's claim) cannot take it ...
    fd = os.open(lock, os.O_RDWR)
    try:
        with pytest.raises(BlockingIOError):
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    finally:
        os.close(fd)
    # ... but this process may claim it again (the command, then its run), until both release.
    inner = outputs.claim([out])
    inner.release()
    assert lock.is_file() and not outputs.busy(out)
    claim.release()
    claim.release()  # twice is once
    assert not lock.exists() and _names(tmp_path) == set()
    # A lock file left by a killed command locks nothing: the next claim takes it.
    lock.write_bytes(b"")
    with outputs.claim([out]):
        assert lock.is_file()
    assert not lock.exists()


def test_a_busy_output_is_refused_naming_it_and_nothing_is_claimed(tmp_path):
    free, taken = tmp_path / "a.png", tmp_path / "b.png"
    with held_elsewhere(taken):
        assert outputs.busy(taken) and not outputs.busy(free)
        with pytest.raises(outputs.OutputBusy, match="another minisim run is writing it") as exc:
            outputs.claim([free, taken], option="--plot-out")
        assert str(exc.value).startswith(f"{taken}: ") and "--plot-out" in str(exc.value)
        # the free one, claimed first, was let go again
        assert not outputs.lock_path(free).exists()
        with pytest.raises(outputs.OutputError, match="another minisim run is writing it"):
            outputs.check_output(taken, outputs.PLOT)
    assert not outputs.busy(taken)


def test_where_no_lock_file_can_be_made_the_claim_holds_nothing_and_is_no_error(tmp_path):
    """A name at the file system's length limit (or a read-only disk) leaves no room for the
    lock file: the command goes on, and writing the output itself says what is wrong."""
    long = tmp_path / ("a" * (os.pathconf(tmp_path, "PC_NAME_MAX") - 3))
    with outputs.claim([long]):
        long.write_bytes(b"written")
    assert _names(tmp_path) == {long.name}


def _calibration(tmp_path: Path) -> Path:
    path = tmp_path / "cal.toml"
    path.write_text(
        f'scenario = "{LOCKDOWN}"\n[set]\nduration = "3h"\n'
        '[parameters."model.drift_per"]\nlow = "0.2s"\nhigh = "1s"\n'
        '[targets]\nclaims = ["fig8a_naive"]\n'
    )
    return path


@pytest.mark.parametrize(
    ("command", "output"),
    [
        (["run", str(LOCKDOWN), "--duration", "1h", "--out", "{d}/x.mcap"], "x.mcap"),
        (
            ["run", str(LOCKDOWN), "--duration", "1h", "--out", "{d}/x.mcap", "--plot"],
            "x.mcap.png",
        ),
        (["run", str(LOCKDOWN), "--duration", "1h", "--no-trace", "--out", "{d}/x.mcap"], None),
        (["evaluate", str(LOCKDOWN), "--duration", "2h", "--out", "{d}/e.json"], "e.json"),
        (["oracle", str(LOCKDOWN), "--duration", "2h", "--out", "{d}"], "oracle-wellbeing.json"),
        (["calibrate", "{cal}", "--out", "{d}"], "calibration.json"),
    ],
    ids=["run", "run-plot", "run-summary", "evaluate", "oracle", "calibrate"],
)
def test_every_command_refuses_an_output_another_is_writing(tmp_path, capsys, command, output):
    """Refused at the start: exit status 2, one line naming the output, nothing written."""
    d = tmp_path / "out"
    d.mkdir()
    args = [a.format(d=d, cal=_calibration(tmp_path)) for a in command]
    output = output or "x.summary.json"  # --no-trace: the summary is the output
    with held_elsewhere(d / output):
        before = _names(d)
        assert main([*args, "--quiet"]) == 2
        assert _names(d) == before  # only the other writer's lock file
    line = _one_line(capsys.readouterr().err)
    assert f"{d / output}: another minisim run is writing it" in line


def test_plot_and_recover_refuse_an_output_another_is_writing(tmp_path, capsys):
    part = tmp_path / "x.mcap.part"
    part.write_bytes(b"\x89MCAP0\r\n")  # a live run's .part: its trace is claimed
    with held_elsewhere(tmp_path / "x.mcap"):
        assert main(["recover", str(part)]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"{part}: another minisim run is writing it" in line
    with held_elsewhere(tmp_path / "p.png"):
        assert main(["plot", str(part), "--out", str(tmp_path / "p.png")]) == 2
        line = _one_line(capsys.readouterr().err)
        assert f"{tmp_path / 'p.png'}: another minisim run is writing it" in line
    assert _names(tmp_path) == {"x.mcap.part"}


def _start(out: Path, cwd: Path, *extra: str) -> subprocess.Popen:
    """A ``minisim run`` of 2000 simulated days in the background: still writing when the test
    starts a second one."""
    return subprocess.Popen(
        [sys.executable, "-m", "minisim", "run", str(LOCKDOWN), "--duration", "2000d"]
        + ["--out", str(out), "--quiet", *extra],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_for(condition, proc: subprocess.Popen | None, what: str, timeout: float = 90) -> None:
    deadline = time.monotonic() + timeout
    while not condition():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"the first run ended before {what}: {proc.stderr.read()}")
        assert time.monotonic() < deadline, f"no {what} after {timeout} s"
        time.sleep(0.05)


@pytest.mark.slow
def test_a_second_run_on_the_same_out_is_refused_until_the_first_is_killed(tmp_path):
    # A summary to plot while the first run writes (its plot path is claimed too).
    other = tmp_path / "other.mcap"
    done = run_minisim(
        "run", LOCKDOWN, "--duration", "1h", "--no-trace", "--out", other, "--quiet", cwd=tmp_path
    )
    assert done.returncode == 0, done.stderr
    out = tmp_path / "x.mcap"
    part = tmp_path / "x.mcap.part"
    first = _start(out, tmp_path, "--plot")
    try:
        _wait_for(part.exists, first, "x.mcap.part")
        before = _names(tmp_path)
        assert {".x.mcap.lock", ".x.mcap.summary.json.lock", ".x.mcap.png.lock"} <= before
        for extra in ([], ["--force"]):
            second = run_minisim(
                "run", LOCKDOWN, "--duration", "1h", "--out", out, "--quiet", *extra, cwd=tmp_path
            )
            assert second.returncode == 2, second.stderr
            line = _one_line(second.stderr)
            assert f"{out}: another minisim run is writing it" in line
        # The run's other outputs are claimed as well: its plot, its summary.
        plot = run_minisim(
            "plot", tmp_path / "other.summary.json", "--out", tmp_path / "x.mcap.png", cwd=tmp_path
        )
        assert plot.returncode == 2 and "x.mcap.png: another minisim run" in _one_line(plot.stderr)
        assert outputs.busy(tmp_path / "x.mcap.summary.json")
        recover = run_minisim("recover", part, cwd=tmp_path)
        assert recover.returncode == 2 and "another minisim run" in _one_line(recover.stderr)
        assert _names(tmp_path) == before  # the refused commands wrote nothing
        assert first.poll() is None
    finally:
        first.send_signal(signal.SIGKILL)
        first.wait(timeout=30)
        first.stderr.close()
    # The killed run's writing process finishes its .part, then its claim is gone with it.
    _wait_for(lambda: not outputs.busy(out), None, "end of the killed run's claim", 60)
    third = run_minisim("run", LOCKDOWN, "--duration", "1h", "--out", out, "--quiet", cwd=tmp_path)
    assert third.returncode == 2 and "a killed run's partial trace" in _one_line(third.stderr)
    third = run_minisim(
        "run", LOCKDOWN, "--duration", "1h", "--out", out, "--quiet", "--force", cwd=tmp_path
    )
    assert third.returncode == 0, third.stderr
    messages = sum(1 for _ in make_reader(io.BytesIO(out.read_bytes())).iter_messages())
    summary = json.loads((tmp_path / "x.mcap.summary.json").read_text())
    assert messages > 0 and summary["trace"] == "x.mcap" and summary["sim_seconds"] == 3600
    # The third run's lock files went with its claims; the killed run's plot lock file is
    # left (nobody removed it) and locks nothing.
    locks = {name for name in _names(tmp_path) if name.endswith(".lock")}
    assert locks == {".x.mcap.png.lock"} and not outputs.busy(tmp_path / "x.mcap.png")


def test_the_oracle_refuses_a_folder_of_the_users_files(tmp_path, capsys):
    """As a study and a reproduction do: its evaluations file and oracle would sit among them."""
    d = tmp_path / "mine"
    d.mkdir()
    (d / "notes.txt").write_text("my notes")
    args = ["oracle", str(LOCKDOWN), "--duration", "2h", "--out", str(d), "--quiet"]
    assert main(args) == 2
    line = _one_line(capsys.readouterr().err)
    assert f"--out {d}: a folder that holds files minisim oracle did not write" in line
    assert _names(d) == {"notes.txt"}
