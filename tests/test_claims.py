"""A claim on an output (minisim.runner.outputs.claim) makes the folders its lock files need;
a command that then writes nothing (a cluster it cannot reach, an error) leaves none behind."""

from __future__ import annotations

from minisim.runner import outputs


def test_folders_made_for_a_claim_are_removed_when_left_empty(tmp_path):
    deep = tmp_path / "a" / "b" / "out.json"
    with outputs.claim([deep]):
        assert (tmp_path / "a" / "b").is_dir()
    assert not (tmp_path / "a").exists()  # nothing was written: no empty folders stay


def test_a_folder_that_holds_an_output_or_was_there_before_stays(tmp_path):
    kept = tmp_path / "kept"
    with outputs.claim([kept / "x" / "out.json"]):
        (kept / "x" / "out.json").write_text("{}")
    assert (kept / "x" / "out.json").read_text() == "{}"
    mine = tmp_path / "mine"
    mine.mkdir()
    with outputs.claim([mine / "out.json"]):
        pass
    assert mine.is_dir()  # the user's (empty) folder is never removed


def test_inspect_of_a_part_a_run_is_writing_says_so_not_recover(tmp_path, capsys):
    """Another process holds the trace's claim (as a run does while it writes): inspect says a
    run is writing it, where it suggested ``minisim recover``, which refuses such a file."""
    import subprocess
    import sys
    import time

    from minisim.cli import main

    trace = tmp_path / "run.mcap"
    part = tmp_path / "run.mcap.part"
    part.write_bytes(b"\x89MCAP0\r\n")
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from minisim.runner import outputs; "
            f"c = outputs.claim([outputs.Path({str(trace)!r})]); print('held', flush=True); "
            "time.sleep(60)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        deadline = time.monotonic() + 10
        while not outputs.busy(trace) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert main(["inspect", str(part)]) == 2
    finally:
        holder.kill()
        holder.wait()
    assert "a minisim run is writing it" in capsys.readouterr().err


def test_the_command_itself_keeps_its_sigint_wherever_multiprocessing_was_imported():
    """minisim.console ignores SIGINT only in a child spawned from the command (one that runs
    the script again as ``__mp_main__``): a process that imported multiprocessing first (this
    one, a test runner) keeps its handler."""
    import importlib
    import multiprocessing  # noqa: F401  (names __main__ __mp_main__ too)
    import signal

    import minisim.console

    before = signal.getsignal(signal.SIGINT)
    importlib.reload(minisim.console)
    assert signal.getsignal(signal.SIGINT) is before
