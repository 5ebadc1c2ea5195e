"""Faults of real file systems (issue 14): a full disk and a read-only one, each a small tmpfs
mounted in a private mount namespace (``unshare -m``), so nothing outside the test sees it.

Mounting needs root or a user namespace; where neither is allowed the tests skip. Each case runs
the real command line inside the namespace and lists the mount afterwards (the mount, and what
is on it, vanish with the namespace).
"""

from __future__ import annotations

import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import LOCKDOWN
from fs_helpers import mount_refused

ROOT = Path(__file__).resolve().parent.parent
MINISIM = f"{shlex.quote(sys.executable)} -m minisim"
#: Fill the mount to the last byte (unbuffered, so the failing write is the last one).
FILL = (
    f'{shlex.quote(sys.executable)} -c "import sys\n'
    "with open(sys.argv[1], 'wb', buffering=0) as f:\n"
    "    try:\n"
    "        while True: f.write(bytes(4096))\n"
    '    except OSError: pass" '
)


@pytest.fixture(scope="module")
def mountable(tmp_path_factory):
    reason = mount_refused(tmp_path_factory.mktemp("mount"))
    if reason is not None:
        pytest.skip(f"{reason} (needs root or a user namespace)")


def in_tmpfs(tmp: Path, size: str, script: str) -> tuple[subprocess.CompletedProcess, list[str]]:
    """Run ``script`` (sh, ``$D`` the mount) with a fresh tmpfs of ``size`` at ``tmp/mnt``; the
    command's result and the names on the mount when it ended."""
    mnt = tmp / "mnt"
    mnt.mkdir()
    wrapper = (
        f"D={shlex.quote(str(mnt))}\n"
        f'mount -t tmpfs -o size={size} tmpfs "$D" || exit 99\n'
        f"( {script} ) > {tmp}/out 2> {tmp}/err; echo $? > {tmp}/rc\n"
        'ls -A "$D"\n'
    )
    listed = subprocess.run(
        ["unshare", "-m", "sh", "-c", wrapper], cwd=tmp, capture_output=True, text=True
    )
    assert listed.returncode == 0, listed.stderr
    rc = int((tmp / "rc").read_text())
    done = subprocess.CompletedProcess(
        script, rc, (tmp / "out").read_text(), (tmp / "err").read_text()
    )
    return done, listed.stdout.split()


def _run(out: str, *extra: str) -> str:
    return (
        f"{MINISIM} run {shlex.quote(str(LOCKDOWN))} --duration 2h --quiet --out {out} "
        + " ".join(extra)
    )


def test_a_read_only_folder_is_refused_before_the_run(mountable, tmp_path):
    done, names = in_tmpfs(tmp_path, "64k", f'mount -o remount,ro "$D" && {_run("$D/x.mcap")}')
    assert done.returncode == 2, done.stderr
    assert done.stderr.strip().endswith("is not writable")
    assert "Traceback" not in done.stderr and len(done.stderr.splitlines()) == 1
    assert names == []


@pytest.mark.slow
def test_a_summary_on_a_full_disk_fails_with_one_message_and_leaves_nothing(mountable, tmp_path):
    done, names = in_tmpfs(
        tmp_path, "64k", f'{FILL} "$D/filler" && {_run("$D/x.mcap", "--no-trace")}'
    )
    assert done.returncode == 1, done.stderr
    assert "x.summary.json: No space left on device" in done.stderr  # which file, and why
    assert "Traceback" not in done.stderr and len(done.stderr.splitlines()) == 1
    assert names == ["filler"]  # no .summary.json.tmp left behind


@pytest.mark.slow
def test_a_trace_on_a_full_disk_fails_with_one_message_and_keeps_its_part(mountable, tmp_path):
    done, names = in_tmpfs(tmp_path, "256k", _run("$D/x.mcap", "--duration", "1d"))
    assert done.returncode == 1, done.stderr
    assert names == ["x.mcap.part"]  # the recoverable part, nothing else
    assert "No space left on device" in done.stderr
    assert "Traceback" not in done.stderr and len(done.stderr.splitlines()) == 1


@pytest.fixture(scope="module")
def finished_trace(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("trace") / "x.mcap"
    subprocess.run(
        [sys.executable, "-m", "minisim", "run", str(LOCKDOWN), "--duration", "2h"]
        + ["--quiet", "--out", str(out)],
        check=True,
        cwd=ROOT,
    )
    return out


@pytest.mark.slow
@pytest.mark.parametrize("fault", ["full", "read-only"])
def test_recover_onto_a_full_or_read_only_disk_says_so_and_leaves_no_tmp(
    mountable, tmp_path, finished_trace, fault
):
    part = shlex.quote(str(finished_trace))
    spoil = f'{FILL} "$D/filler"' if fault == "full" else 'mount -o remount,ro "$D"'
    done, names = in_tmpfs(
        tmp_path,
        "1m",
        f'cp {part} "$D/x.mcap.part" && {spoil} && {MINISIM} recover "$D/x.mcap.part"',
    )
    assert done.returncode == 2, done.stderr
    cause = "No space left on device" if fault == "full" else "Read-only file system"
    assert done.stderr.strip().endswith(f"cannot write ({cause})")
    assert "Traceback" not in done.stderr
    assert sorted(names) == (["filler", "x.mcap.part"] if fault == "full" else ["x.mcap.part"])


def test_a_full_tmpdir_stops_the_series_spill_with_a_located_message(mountable, tmp_path):
    # The long-run series (minisim.measure.tally) go to unnamed files in TMPDIR: when that disk
    # fills,
    # the error says where and what for, and no file is left there.
    code = (
        "import tempfile, sys\n"
        "from minisim.measure.tally import SpilledSeries\n"
        "assert tempfile.gettempdir() == sys.argv[1]\n"
        "with open(sys.argv[1] + '/filler', 'wb', buffering=0) as f:\n"
        "    try:\n"
        "        while True: f.write(bytes(4096))\n"
        "    except OSError: pass\n"
        "s = SpilledSeries(spill=4)\n"
        "try:\n"
        "    for _ in range(10**5): s.append(1.0)\n"
        "except OSError as exc:\n"
        "    print(exc.errno, exc.filename, exc.strerror)\n"
    )
    script = f'TMPDIR="$D" {shlex.quote(sys.executable)} -c {shlex.quote(code)} "$D"'
    done, names = in_tmpfs(tmp_path, "64k", script)
    assert done.returncode == 0, done.stderr
    errno, where, message = done.stdout.strip().split(" ", 2)
    assert (errno, where) == ("28", str(tmp_path / "mnt"))
    assert message.startswith("No space left on device (a long run keeps D-14's series")
    assert names == ["filler"]
