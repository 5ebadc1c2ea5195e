"""Hostile outputs (issue 28, class 12): a full disk under a sweep or a study. A row that cannot be
written is cut off and reported in one line (exit status 1), every complete row kept; a half-written
last line is cut off on resume. The disk: an injected ENOSPC, or a small tmpfs where one mounts."""

from __future__ import annotations

import errno
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim
from fs_helpers import mount_refused
from hostile_helpers import _names, _one_line
from sweep_helpers import SMALL  # two cells x three seeds of 6 h: rows of 2.5-3 kB

from minisim.cli import main
from minisim.runner import results as rf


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


@pytest.mark.slow
def test_a_sweep_on_a_really_full_tmpfs_keeps_whole_rows_and_resumes(tmp_path):
    reason = mount_refused(tmp_path, "64k")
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
