"""Crash safety of the trace's writing process: a killed run leaves a .part that recover turns
into a valid trace, a writer never closed lets the program end, a daemon process writes in
process, and the writing process reads batches ahead up to a bound."""

from __future__ import annotations

import signal
import time
from pathlib import Path

import pytest
from conftest import run_minisim, start_long_run
from trace_helpers import LOCKDOWN, assert_each_lane_in_time_order, read_all, write_trace

from minisim.scenario import load_scenario


def _processes_mentioning(text: str) -> list[int]:
    """Live processes whose command line contains ``text`` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
                state = (entry / "stat").read_text().split(") ")[1][0]
            except OSError:
                continue
            if text in cmdline and state != "Z":
                found.append(int(entry.name))
    return found


@pytest.mark.slow
def test_a_killed_run_leaves_a_part_file_that_recover_turns_into_a_valid_trace(tmp_path):
    out = tmp_path / "killed.mcap"
    part = Path(f"{out}.part")
    proc = start_long_run(out, tmp_path)
    deadline = time.time() + 60
    while time.time() < deadline and (not part.exists() or part.stat().st_size < 200_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    # The writer process sees its parent die (the pipe's EOF) and ends too, closing the file.
    deadline = time.time() + 20
    while time.time() < deadline and _processes_mentioning(str(out)):
        time.sleep(0.1)
    assert not _processes_mentioning(str(out))
    assert part.exists() and not out.exists()
    p = run_minisim("recover", part, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    saved = int(p.stdout.split("recovered ")[1].split()[0])
    assert saved > 1000
    messages, summary, _ = read_all(out)
    assert summary.statistics.message_count == saved == len(messages)
    assert_each_lane_in_time_order(messages)
    # Never overwrites what exists.
    again = run_minisim("recover", part, cwd=tmp_path)
    assert again.returncode == 2 and "already exists" in again.stderr


def _trace_in_this_process(path: str) -> bool:
    import multiprocessing as mp

    scenario = load_scenario(LOCKDOWN, {"duration": "3h"})
    write_trace(Path(path), scenario, seed=4)
    return mp.current_process().daemon


def test_a_daemon_process_writes_the_same_trace_in_process(tmp_path):
    """Pool workers are daemons and may not start the writer's process: same bytes anyway."""
    import multiprocessing as mp

    here, there = tmp_path / "main.mcap", tmp_path / "daemon.mcap"
    assert not _trace_in_this_process(str(here))
    with mp.get_context("fork").Pool(1) as pool:
        assert pool.apply(_trace_in_this_process, (str(there),))  # it did run as a daemon
    assert there.read_bytes() == here.read_bytes()
    assert not there.with_name(there.name + ".part").exists()


@pytest.mark.slow
def test_a_writer_never_closed_does_not_keep_the_program_from_ending(tmp_path):
    """The writing process ignores SIGTERM: without close() the program must still exit (the
    pipe closes at exit, the process ends), leaving a .part that recover reads."""
    out = tmp_path / "forgot.mcap"
    script = (
        "from pathlib import Path\n"
        "from minisim.sim import simulation\n"
        "from minisim.scenario import load_scenario\n"
        "from minisim.trace.writer import TraceWriter\n"
        f"sc = load_scenario({str(LOCKDOWN)!r}, {{'duration': '2h'}})\n"
        f"w = TraceWriter(Path({str(out)!r}), sc, seed=0, mode='shared')\n"
        "simulation.run(sc, 0, subscribers=[w])\n"
    )
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", script], timeout=120, check=False)
    assert proc.returncode == 0
    part = Path(f"{out}.part")
    assert part.exists() and not out.exists()
    p = run_minisim("recover", part, cwd=tmp_path)
    assert p.returncode == 0, p.stderr


@pytest.mark.slow
def test_the_writing_process_reads_batches_ahead_up_to_a_bound():
    # The simulation's process must not wait for the writer to finish a batch before it can
    # send the next (both processes' work per batch varies), nor run ahead without limit.
    import multiprocessing as mp
    import threading

    from minisim.trace import writing_process as w

    sending, receiving = mp.Pipe()
    batches = w._read_ahead(receiving)
    batch = bytes(150_000)  # the socket's buffer holds one of these, the reader the rest
    assert w._READ_AHEAD >= 3

    def send(n):
        return threading.Thread(
            target=lambda: [sending.send_bytes(batch) for _ in range(n)], daemon=True
        )

    ahead = send(w._READ_AHEAD + 1)
    ahead.start()
    ahead.join(timeout=30)
    assert not ahead.is_alive()  # sent while nothing was taken
    too_far = send(80)
    too_far.start()
    too_far.join(timeout=2)
    assert too_far.is_alive()  # held back: the reader's queue is full
    assert all(batches() == batch for _ in range(w._READ_AHEAD + 81))
    too_far.join(timeout=30)
    assert not too_far.is_alive()
    sending.send_bytes(b"")
    assert batches() == b""
    sending.close()
