"""Hostile outputs (issue 28): two commands writing one output (class 9), and a full disk under
a sweep or a study (class 12).

One writer per output: a command claims every file it writes (an exclusive ``flock`` on a hidden
lock file beside it) for its whole life, so a second command on the same output is refused at
its start with one line (exit status 2, nothing written), and a killed command's claim dies with
it. A results file is written a whole line at a time: a row that cannot be written is cut off
again and reported in one line (exit status 1) with every complete row kept; a half-written last
line found on resume is ignored, reported and cut off before appending.

Real files and real runs throughout; the only stand-in is the injected ``OSError(ENOSPC)`` at the
one function that writes a row (and, where a small tmpfs can be mounted, a disk really full).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import io
import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim
from mcap.reader import make_reader

from minisim.cli import main
from minisim.runner import outputs
from minisim.runner import results as rf

#: Two cells x three seeds of a 6-hour twins run (about 0.1 s each): rows of 2.5-3 kB.
SMALL = f"""
name = "small"
scenario = "{LOCKDOWN}"
seeds = 3
mode = "twins"

[set]
duration = "6h"

[grid]
"perception.user.miss_rate" = [0, 0.3]
"""


def _sweep(folder: Path) -> Path:
    path = folder / "sweep.toml"
    path.write_text(SMALL)
    return path


def _lines(path: Path) -> list[bytes]:
    """The lines of ``path``, each checked to be a whole row (JSON, newline-terminated)."""
    data = path.read_bytes()
    assert data == b"" or data.endswith(b"\n"), f"{path} ends in a partial line"
    lines = data.splitlines(keepends=True)
    for line in lines:
        assert isinstance(json.loads(line)["run"], str)
    return lines


def _one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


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


def _names(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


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


# --------------------------------------------------------------------------------------------
# Class 12: a full disk while rows are appended


def _failing_write(after: int):
    """:func:`results._write_line` that writes ``after`` rows, then half of the next one and
    fails as a full disk does (a short write, then ENOSPC)."""
    real = rf._write_line
    calls = [0]

    def write(handle, line: bytes) -> None:
        calls[0] += 1
        if calls[0] <= after:
            return real(handle, line)
        handle.write(line[: len(line) // 2])
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    return write


def _row(i: int) -> dict:
    return {"run": f"r{i}", "status": "ok", "text": "é" * 50 + str(i)}


@pytest.mark.parametrize("fault", ["write", "fsync"])
def test_a_row_that_cannot_be_written_is_cut_off_and_the_complete_rows_kept(
    tmp_path, monkeypatch, fault
):
    path = tmp_path / "results.jsonl"
    results = rf.ResultsFile.open(path, None, resume=False)
    try:
        results.append(_row(0))
        results.append(_row(1))
        kept = path.read_bytes()
        with monkeypatch.context() as m:
            if fault == "write":
                m.setattr(rf, "_write_line", _failing_write(after=0))
            else:

                def fsync(fd: int) -> None:
                    raise OSError(errno.EIO, os.strerror(errno.EIO))

                m.setattr(os, "fsync", fsync)
            with pytest.raises(rf.ResultsWriteError) as caught:
                results.append(_row(2))
        exc = caught.value
        assert isinstance(exc, OSError) and exc.filename == str(path) and exc.kept == 2
        assert exc.errno == (errno.ENOSPC if fault == "write" else errno.EIO)
        message = exc.message()
        assert message.startswith(f"{path}: cannot append a row: {exc.strerror}; ")
        assert "its 2 complete rows are kept" in message and "\n" not in message
        assert path.read_bytes() == kept and len(results.rows) == 2
        results.append(_row(3))  # space again: appending goes on after the complete rows
    finally:
        results.close()
    assert [json.loads(line)["run"] for line in _lines(path)] == ["r0", "r1", "r3"]


def test_a_partial_last_line_is_ignored_then_cut_off_before_appending(tmp_path):
    path = tmp_path / "results.jsonl"
    whole = b"".join(json.dumps(_row(i)).encode() + b"\n" for i in range(2))
    path.write_bytes(whole + b'{"run": "r2", "sta')
    rows, end = rf.read_rows(path)
    assert [r["run"] for r in rows] == ["r0", "r1"] and end == len(whole)
    with pytest.raises(rf.ResultsError, match="already holds results"):
        rf.ResultsFile.open(path, None, resume=False)
    results = rf.ResultsFile.open(path, None, resume=True)
    try:
        assert results.dropped == 18 and path.read_bytes() == whole  # cut before any append
        results.append(_row(2))
    finally:
        results.close()
    assert [json.loads(line)["run"] for line in _lines(path)] == ["r0", "r1", "r2"]


@pytest.mark.slow
def test_a_sweep_on_a_full_disk_ends_with_one_line_and_resumes(tmp_path, monkeypatch, capsys):
    sweep, out = _sweep(tmp_path), tmp_path / "out"
    results = out / "results.jsonl"
    args = ["sweep", str(sweep), "--out", str(out), "--workers", "1", "--quiet"]
    with monkeypatch.context() as m:
        m.setattr(rf, "_write_line", _failing_write(after=2))
        assert main(args) == 1
    line = _one_line(capsys.readouterr().err)
    assert line.startswith(f"error: {results}: cannot append a row: No space left on device;")
    assert "its 2 complete rows are kept: rerun with --resume" in line
    kept = _lines(results)
    assert len(kept) == 2
    assert main([*args, "--resume"]) == 0
    after = _lines(results)
    assert after[:2] == kept and len(after) == 6
    assert len({json.loads(r)["run"] for r in after}) == 6


@pytest.mark.slow
def test_a_study_on_a_full_disk_ends_with_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("MINISIM_CACHE", "off")
    study = tmp_path / "tiny.toml"
    study.write_text(
        'name = "tiny"\nlearners = ["q_learning", "dyna_q_plus"]\nreference = "q_learning"\n'
        'seeds = 2\nhouseholds = 2\nduration = "2h"\ncheckpoints = "1h"\n'
        f'[[world]]\nname = "literal"\nscenario = "{LOCKDOWN.as_posix()}"\n'
        '[grid]\n"perception.user.miss_rate" = [0, 0.3]\n'
    )
    out = tmp_path / "out"
    monkeypatch.setattr(rf, "_write_line", _failing_write(after=1))
    assert main(["study", str(study), "--out", str(out), "--workers", "1", "--quiet"]) == 1
    line = _one_line(capsys.readouterr().err)
    runs = out / "runs.jsonl"
    assert line.startswith(f"error: {runs}: cannot append a row: No space left on device;")
    assert "its 1 complete row is kept: rerun the same command" in line
    assert len(_lines(runs)) == 1


@pytest.mark.slow
def test_a_planted_partial_line_is_ignored_and_reported_on_resume(tmp_path):
    sweep, out = _sweep(tmp_path), tmp_path / "out"
    results = out / "results.jsonl"
    done = run_minisim("sweep", sweep, "--out", out, "--workers", "1", "--quiet", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    lines = _lines(results)
    results.write_bytes(b"".join(lines[:2]) + lines[2][:100])
    resumed = run_minisim(
        "sweep", sweep, "--out", out, "--workers", "1", "--quiet", "--resume", cwd=tmp_path
    )
    assert resumed.returncode == 0, resumed.stderr
    assert _one_line(resumed.stderr) == f"{results}: dropped a half-written last line (100 bytes)"
    assert "4 new, 2 already there" in resumed.stdout
    after = _lines(results)
    assert after[:2] == lines[:2] and len(after) == 6
    assert len({json.loads(r)["run"] for r in after}) == 6


@pytest.mark.slow
def test_a_sweep_whose_runs_all_failed_exits_1_and_keeps_its_rows(tmp_path):
    sweep, out = _sweep(tmp_path), tmp_path / "out"
    out.mkdir()
    (out / "traces").write_text("a file where --trace wants a folder: every run fails\n")
    done = run_minisim(
        "sweep", sweep, "--out", out, "--workers", "2", "--trace", "--plot", cwd=tmp_path
    )
    assert done.returncode == 1, done.stderr
    line = _one_line(done.stderr)
    assert line.startswith("error: every run failed (first: OutputError: ")
    assert "is not a folder" in line and str(out / "results.jsonl") in line
    rows = [json.loads(r) for r in _lines(out / "results.jsonl")]
    assert len(rows) == 6 and {r["status"] for r in rows} == {"error"}
    assert _names(out) == {"results.jsonl", "traces"}  # no tables drawn of nothing, no plot


# --------------------------------------------------------------------------------------------
# A disk really full: a small tmpfs in a private mount namespace (root or a user namespace)


def _mount_refused(tmp: Path) -> str | None:
    if shutil.which("unshare") is None:
        return "no unshare(1)"
    probe = tmp / "probe"
    probe.mkdir()
    done = subprocess.run(
        [
            "unshare",
            "-m",
            "sh",
            "-c",
            f"mount -t tmpfs -o size=64k tmpfs {shlex.quote(str(probe))}",
        ],
        capture_output=True,
        text=True,
    )
    return None if done.returncode == 0 else f"cannot mount a tmpfs: {done.stderr.strip()}"


@pytest.mark.slow
def test_a_sweep_on_a_really_full_tmpfs_keeps_whole_rows_and_resumes(tmp_path):
    reason = _mount_refused(tmp_path)
    if reason is not None:
        pytest.skip(f"{reason} (needs root or a user namespace)")
    sweep = _sweep(tmp_path)
    py = shlex.quote(sys.executable)
    minisim = f"{py} -m minisim sweep {shlex.quote(str(sweep))} --out $D/sw --workers 1 --quiet"
    # 64 kB filled to the last page, then 8 kB freed: room for two or three rows of six.
    script = f"""
D={shlex.quote(str(tmp_path / "mnt"))}
mkdir "$D" && mount -t tmpfs -o size=64k tmpfs "$D" || exit 99
{py} -c "
import sys
with open(sys.argv[1], 'wb', buffering=0) as f:
    try:
        while True: f.write(bytes(4096))
    except OSError: pass
" "$D/filler"
truncate -s -8192 "$D/filler"
{minisim} > full.out 2> full.err; echo $? > full.rc
cp "$D/sw/results.jsonl" full.jsonl
rm "$D/filler"
{minisim} --resume > resumed.out 2> resumed.err; echo $? > resumed.rc
cp "$D/sw/results.jsonl" resumed.jsonl
"""
    done = subprocess.run(
        ["unshare", "-m", "sh", "-c", script], cwd=tmp_path, capture_output=True, text=True
    )
    assert done.returncode == 0, done.stderr
    assert (tmp_path / "full.rc").read_text().strip() == "1", (tmp_path / "full.err").read_text()
    line = _one_line((tmp_path / "full.err").read_text())
    assert "sw/results.jsonl: cannot append a row: No space left on device; its " in line
    kept = _lines(tmp_path / "full.jsonl")
    rows = "1 complete row is" if len(kept) == 1 else f"{len(kept)} complete rows are"
    assert 1 <= len(kept) < 6 and f"its {rows} kept" in line
    resumed = (tmp_path / "resumed.err").read_text()
    assert (tmp_path / "resumed.rc").read_text().strip() == "0", resumed
    after = _lines(tmp_path / "resumed.jsonl")
    assert after[: len(kept)] == kept and len(after) == 6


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


@pytest.mark.parametrize(
    "edited",
    [
        {"run": "r1"},  # no status
        {"run": "r1", "status": "done"},
        {"run": "r1", "status": "ok", "summary": [1, 2]},
    ],
)
def test_a_hand_edited_row_is_refused_on_resume_with_its_line(tmp_path, edited):
    """Rows as minisim writes them, or a message naming the line: not a KeyError later on."""
    path = tmp_path / "results.jsonl"
    path.write_text(json.dumps(_row(0)) + "\n" + json.dumps(edited) + "\n")
    with pytest.raises(rf.ResultsError, match=r"results\.jsonl:2: not a row as minisim writes"):
        rf.ResultsFile.open(path, None, resume=True)
