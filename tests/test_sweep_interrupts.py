"""A sweep interrupted: stopped by Ctrl-C (the command's or its process group's, on the pool
or Dask) then resumed, a dead worker's run retried once, a killed command leaving no process
behind. Real one-day runs in real worker processes."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim
from sweep_helpers import _comparable, _flat, _rows, _run_api, _write

from minisim.studies.sweep import runs as sw

#: 24 one-day runs in shared mode (about 0.2 s each): long enough to be stopped or hit mid-way.
MEDIUM = f"""
name = "medium"
scenario = "{LOCKDOWN}"
seeds = 8

[set]
duration = "1d"

[grid]
"perception.user.false_rate" = [0, 0.05, 0.2]
"""


@pytest.fixture(scope="module")
def medium(tmp_path_factory) -> tuple[Path, list[dict]]:
    """The medium sweep run once, uninterrupted: (sweep file, its rows)."""
    folder = tmp_path_factory.mktemp("medium")
    path = _write(folder, MEDIUM)
    _run_api(path, folder / "clean", workers=2)
    return path, _rows(folder / "clean" / sw.RESULTS)


@pytest.mark.slow
def test_stopped_by_ctrl_c_then_resumed_has_every_run_exactly_once(medium, tmp_path):
    path, clean = medium
    out = tmp_path / "out"
    results = out / sw.RESULTS
    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "sweep", str(path), "--out", str(out)],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while not (results.exists() and results.read_text().count("\n") >= 2):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "--resume" in stdout
    kept = _rows(results)
    assert 2 <= len(kept) < len(clean)
    # A crash while writing leaves a torn last line: resuming cuts it off.
    with results.open("a") as f:
        f.write('{"run": "0123')
    p = run_minisim("sweep", path, "--out", out, "--resume", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert f"{len(clean) - len(kept)} new, {len(kept)} already there" in _flat(p.stdout)
    rows = _rows(results)
    assert sorted(r["run"] for r in rows) == sorted(r["run"] for r in clean)
    assert rows[: len(kept)] == kept
    assert _comparable(rows) == _comparable(clean)


@pytest.mark.slow
def test_ctrl_c_to_the_process_group_stops_a_dask_sweep_without_a_workers_traceback(
    medium, tmp_path
):
    """A terminal's Ctrl-C reaches every process of the group: the LocalCluster's workers too.
    They ignore it (minisim.console); the command stops, 130, and no worker prints its own."""
    path, _ = medium
    out = tmp_path / "out"
    results = out / sw.RESULTS
    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "sweep", str(path), "--out", str(out), "--dask", "local"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,  # its own process group, as a shell gives a command
    )
    deadline = time.monotonic() + 120
    while not (results.exists() and results.read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert "--resume" in stdout


@pytest.mark.slow
def test_a_run_whose_worker_dies_is_retried_once(medium, tmp_path):
    psutil = pytest.importorskip("psutil")
    path, clean = medium
    out = tmp_path / "out"
    results = out / sw.RESULTS
    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "sweep", str(path), "--out", str(out), "--quiet"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )

    def workers() -> list:
        # The pool's workers are forked by the fork server, a child of the sweep.
        found = []
        for child in psutil.Process(proc.pid).children(recursive=True):
            try:
                if child.ppid() != proc.pid:
                    found.append(child)
            except psutil.NoSuchProcess:
                pass
        return found

    deadline = time.monotonic() + 60
    while not (results.exists() and results.read_text().count("\n") >= 1 and workers()):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    workers()[0].kill()
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 0, stderr
    rows = _rows(results)
    assert sorted(r["run"] for r in rows) == sorted(r["run"] for r in clean)
    assert all(r["status"] == "ok" for r in rows)
    assert any(r["attempts"] == 2 for r in rows)
    assert _comparable(rows) == _comparable(clean)


@pytest.mark.slow
def test_a_killed_sweep_leaves_no_process_behind(medium, tmp_path):
    """SIGKILL of the command: its workers, their fork server and the resource tracker end
    within seconds (each worker watches the command that owns its pool)."""
    psutil = pytest.importorskip("psutil")
    path, _ = medium
    out = tmp_path / "out"
    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "sweep", str(path), "--out", str(out), "--quiet"],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    deadline = time.monotonic() + 60
    parent = psutil.Process(proc.pid)
    while len(parent.children(recursive=True)) < 3:  # tracker, fork server, workers
        assert proc.poll() is None and time.monotonic() < deadline
        time.sleep(0.05)
    children = parent.children(recursive=True)
    proc.kill()
    proc.wait()
    gone, alive = psutil.wait_procs(children, timeout=15)
    assert alive == [], [p.cmdline()[-1][:60] for p in alive]
