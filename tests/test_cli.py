"""The command line, run as users run it: a real subprocess, real files."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import orjson
import pytest
from conftest import run_minisim, start_long_run
from mcap.reader import make_reader

ROOT = Path(__file__).resolve().parent.parent
LOCKDOWN = ROOT / "scenarios" / "lockdown-house.toml"


@pytest.mark.slow
def test_run_writes_the_summary_with_the_documented_keys(tmp_path):
    out = tmp_path / "t" / "run.mcap"
    p = run_minisim("run", LOCKDOWN, "--seed", 3, "--duration", "12h", "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    summary = json.loads(Path(f"{out}.summary.json").read_text())
    for key in (
        "scenario",
        "seed",
        "mode",
        "sim_seconds",
        "wall_seconds",
        "interrupted",
        "actions",
        "failures",
        "wellbeing",
        "learners",
    ):
        assert key in summary
    assert summary["scenario"] == "lockdown-house" and summary["seed"] == 3
    assert summary["sim_seconds"] == 12 * 3600 and summary["interrupted"] is False
    assert set(summary["wellbeing"]) == {"first_5h_mean", "last_5h_mean"}
    assert set(summary["learners"]) == {"q_learning", "q_lambda", "dyna_q_plus"}
    for entry in summary["learners"].values():
        assert len(entry["policy"]) == 16 and 0 <= entry["policy_agreement"] <= 16
        assert len(entry["q_table"]) == 16 and all(len(row) == 8 for row in entry["q_table"])
        assert entry["real_updates"] == summary["actions"]
        # D-14 over the states whose Fig. 7 action ran at least once.
        assert 0 < entry["convergence_states"] <= 16
        assert entry["convergence_steps_mean"] >= 1 and entry["mse_mean"] >= 0
        assert len(entry["wrong_states"]) == 16 - entry["policy_agreement"]
    assert "Greedy policy per state" in p.stdout
    # what the figures are: the acting learner, the judging's households, the scale, failures
    flat = " ".join(p.stdout.split())
    assert "shared mode: dyna_q_plus acts, every learner learns from it" in flat
    assert "mean wellbeing (0–100) on 4 held-out households of 12h, after a 1h warm-up" in flat
    assert f"failures {summary['failures']} (behaviours that failed at their start or lost" in flat
    assert summary["failures"] == summary["outcomes"]["failed"] + summary["outcomes"]["lost"]
    assert out.exists() and not Path(f"{out}.part").exists()  # the trace, finished and renamed
    assert "trace: " in p.stdout
    # Into a pipe (a log file) no progress bar is drawn, and none leaves an empty line behind.
    assert p.stderr == ""


@pytest.mark.slow
def test_default_summary_path_follows_the_scenario_and_seed(tmp_path):
    p = run_minisim(
        "run", LOCKDOWN, "--seed", 2, "--duration", "6h", "--no-trace", "--quiet", cwd=tmp_path
    )
    assert p.returncode == 0, p.stderr
    assert (tmp_path / "traces" / "lockdown-house-seed2.summary.json").exists()
    assert not (tmp_path / "traces" / "lockdown-house-seed2.mcap").exists()  # --no-trace
    assert not (tmp_path / "traces" / "lockdown-house-seed2.mcap.summary.json").exists()
    assert p.stdout == ""


@pytest.mark.slow
def test_a_summary_never_sits_beside_a_trace_it_does_not_describe(tmp_path):
    """A traced run, then an untraced run of another mode at the same default path: the trace
    keeps its own summary; the untraced run's summary has a name of its own."""
    traces = tmp_path / "traces"
    p = run_minisim("run", LOCKDOWN, "--duration", "2h", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    beside = traces / "lockdown-house-seed0.mcap.summary.json"
    first = json.loads(beside.read_text())
    assert first["mode"] == "shared" and first["trace"] == "lockdown-house-seed0.mcap"
    p = run_minisim(
        "run",
        LOCKDOWN,
        "--duration",
        "2h",
        "--mode",
        "twins",
        "--no-trace",
        "--quiet",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    assert json.loads(beside.read_text()) == first
    alone = json.loads((traces / "lockdown-house-seed0.summary.json").read_text())
    assert alone["mode"] == "twins" and alone["trace"] is None


@pytest.mark.slow
def test_twins_mode_gives_each_learner_its_own_robot_figures(tmp_path):
    out = tmp_path / "twins.mcap"
    p = run_minisim(
        "run",
        LOCKDOWN,
        "--mode",
        "twins",
        "--duration",
        "6h",
        "--out",
        out,
        "--quiet",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    summary = json.loads(Path(f"{out}.summary.json").read_text())
    assert summary["mode"] == "twins"
    for entry in summary["learners"].values():
        assert {"actions", "failures", "wellbeing"} <= set(entry)
        assert entry["real_updates"] == entry["actions"]
    assert summary["actions"] == sum(e["actions"] for e in summary["learners"].values())


@pytest.mark.slow
def test_a_bad_scenario_is_a_located_error_exit_2_and_nothing_written(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[[person]]\nname = "a"\nvisits = ["08:00-09:00"]\n'
        '[[person]]\nname = "b"\nvisits = ["10:00-12:00", "11:00-13:00"]\n'
        "[perception.user]\nmiss_rate = 1.5\n"
    )
    p = run_minisim("run", bad, cwd=tmp_path)
    assert p.returncode == 2
    assert "Traceback" not in p.stderr
    # a person is named by name, not by the index of their table
    assert "bad.toml" in p.stderr and 'person "b": visits[1]' in p.stderr
    assert "perception.user.miss_rate" in p.stderr
    assert not (tmp_path / "traces").exists()


@pytest.mark.slow
def test_a_missing_file_and_bad_options_exit_2(tmp_path):
    p = run_minisim("run", tmp_path / "nope.toml", cwd=tmp_path)
    assert p.returncode == 2 and "nope.toml" in p.stderr and "Traceback" not in p.stderr
    p = run_minisim("run", LOCKDOWN, "--seed", -1, cwd=tmp_path)
    assert p.returncode == 2 and "non-negative" in p.stderr
    p = run_minisim("run", LOCKDOWN, "--duration", "5 parsecs", cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert not (tmp_path / "traces").exists()


@pytest.mark.slow
def test_ctrl_c_writes_an_interrupted_summary_and_a_finished_trace_and_exits_130(tmp_path):
    out = tmp_path / "long.mcap"
    proc = start_long_run(out, tmp_path)
    part = Path(f"{out}.part")
    # The run is under way once its trace holds more than the header: a slice was simulated.
    _signal_when(proc, lambda: part.exists() and part.stat().st_size > 4096)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    summary = json.loads(Path(f"{out}.summary.json").read_text())
    assert summary["interrupted"] is True
    assert 0 < summary["sim_seconds"] < 2000 * 86400
    assert summary["actions"] > 0
    # The trace is finished and renamed, and says it was interrupted.
    assert out.exists() and not Path(f"{out}.part").exists()
    with out.open("rb") as f:
        reader = make_reader(f)
        stats = reader.get_summary().statistics
        logs = [orjson.loads(m.data)["message"] for _, _, m in reader.iter_messages(["/log"])]
    assert logs[-1] == "run interrupted"
    assert stats.message_end_time - stats.message_start_time == summary["sim_seconds"] * 1e9
    # and inspect says so (a finished run's trace is checked in the next test)
    shown = run_minisim("inspect", out, cwd=tmp_path).stdout
    assert "stopped early: " in shown and " of the 2000d the run was to live" in shown


def test_inspect_says_nothing_of_stopping_for_a_finished_run(tmp_path):
    out = tmp_path / "short.mcap"
    assert (
        run_minisim("run", LOCKDOWN, "--duration", "1h", "--out", out, cwd=tmp_path).returncode == 0
    )
    shown = run_minisim("inspect", out, cwd=tmp_path).stdout
    assert "(1:00:00)" in shown.splitlines()[1] and "stopped early" not in shown


def _signal_when(proc, ready, *, timeout=60.0):
    """SIGINT ``proc`` as soon as ``ready()`` holds (polled every 5 ms)."""
    deadline = time.monotonic() + timeout
    while not ready():
        assert proc.poll() is None, "the run ended before the moment to interrupt it"
        assert time.monotonic() < deadline
        time.sleep(0.005)
    proc.send_signal(signal.SIGINT)


@pytest.mark.slow
def test_ctrl_c_while_judging_ends_the_judging_exit_130_without_its_figures(tmp_path):
    out = tmp_path / "judged.mcap"
    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "run", LOCKDOWN, "--duration", "6h", "--out", out]
        + ["--set", "metrics.judge_households=1000"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    # When the simulation has ended the run judges (1000 held-out households, about 10 s)
    # while the writing process finishes the trace: its .part ends with MCAP's closing magic.
    part = Path(f"{out}.part")

    def judging() -> bool:
        try:
            with part.open("rb") as f:
                f.seek(-8, 2)  # (the same magic opens the file: a finished one is bigger)
                return f.tell() > 4096 and f.read() == b"\x89MCAP0\r\n"
        except OSError:  # not there yet, or shorter than the magic
            return False

    _signal_when(proc, judging)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr == ""  # no traceback
    assert "interrupted while judging the greedy policies" in stdout
    summary = json.loads(Path(f"{out}.summary.json").read_text())
    assert summary["interrupted"] is True and summary["sim_seconds"] == 6 * 3600
    for entry in summary["learners"].values():
        assert "greedy_value" not in entry and len(entry["policy"]) == 16
    assert out.exists() and not part.exists()  # the trace is whole, and renamed


@pytest.mark.slow
def test_ctrl_c_while_drawing_the_plot_finishes_it_and_says_so(tmp_path):
    out = tmp_path / "drawn.mcap"
    summary, png = Path(f"{out}.summary.json"), Path(f"{out}.png")
    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "run", LOCKDOWN, "--duration", "3h", "--out", out]
        + ["--plot", "--set", "metrics.judge_households=0"],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    _signal_when(proc, summary.exists)  # written before the report and the plot
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert stderr.strip() in (
        "interrupted while writing the plot: every output is complete",
        "interrupted while writing the summary: every output is complete",
    )
    assert json.loads(summary.read_text())["interrupted"] is False
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and f"plot: {png}" in stdout


def test_help_and_option_errors_import_none_of_the_simulator(tmp_path):
    """Start-up: the command line imports a command's modules only when it runs, so
    ``minisim --help`` and a refused option never wait for the scenario loader or SimPy."""
    code = (
        "import sys\n"
        "from minisim.cli import main\n"
        "try:\n"
        "    main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "heavy = sorted(m for m in sys.modules if m.split('.')[:2] in (\n"
        "    ['minisim', 'scenario'], ['minisim', 'sim'], ['minisim', 'runner'],\n"
        "    ['minisim', 'measure'], ['minisim', 'trace'], ['minisim', 'learners'])\n"
        "    or m in ('simpy', 'numpy', 'scipy', 'matplotlib'))\n"
        "print(heavy)\n"
    )
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert p.stdout.strip().splitlines()[-1] == "[]"


def test_ctrl_c_while_the_command_line_starts_is_exit_130_without_a_traceback(monkeypatch, capsys):
    import builtins
    import importlib

    from minisim import console

    real_import = builtins.__import__

    def interrupted(name, *args, **kwargs):
        if name == "minisim.cli":
            raise KeyboardInterrupt  # what SIGINT raises in the middle of an import
        return real_import(name, *args, **kwargs)

    monkeypatch.delitem(sys.modules, "minisim.cli", raising=False)
    monkeypatch.setattr(builtins, "__import__", interrupted)
    assert console.main() == 130
    assert capsys.readouterr().err == "interrupted\n"
    monkeypatch.undo()
    importlib.import_module("minisim.cli")


def test_a_ctrl_c_that_python_swallows_still_ends_the_command_with_130(monkeypatch, capsys):
    """Python swallows an exception raised in a finalizer ("Exception ignored in ..."): a
    Ctrl-C landing there once let `minisim reproduce` run on to the end and exit 0."""
    from minisim import cli
    from minisim.cli import schedule

    load = schedule.load_checked

    class Dropped:
        def __del__(self):
            signal.raise_signal(signal.SIGINT)  # its KeyboardInterrupt is raised in here

    def loading(*args, **kwargs):
        Dropped()
        return load(*args, **kwargs)

    swallowed = []
    monkeypatch.setattr(sys, "unraisablehook", lambda u: swallowed.append(u.exc_type))
    monkeypatch.setattr(schedule, "load_checked", loading)
    status = cli.main(["schedule", "scenarios/lockdown-house.toml", "--days", "1", "--quiet"])
    assert swallowed == [KeyboardInterrupt]  # Python swallowed it, as in the report
    assert status == 130
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # put back
    assert "interrupted" in capsys.readouterr().err


@pytest.mark.parametrize(
    ("text", "says"),
    [
        ("0", "expected a positive duration, got '0'"),  # not '"0s"?', which is refused too
        ("90", 'a duration needs a unit: "90s"'),
        ("5x", 'found "5x"'),
        ("-5d", 'expected a duration that is not negative, found "-5d"'),
    ],
)
def test_the_duration_option_says_what_an_option_accepts(text, says):
    import argparse

    from minisim.cli.common import duration_arg

    with pytest.raises(argparse.ArgumentTypeError) as caught:
        duration_arg(text)
    assert says in str(caught.value)
    assert "a number of seconds" not in str(caught.value)  # TOML's, not an option's


def test_version_prints_the_packages_version(capsys):
    from minisim import __version__
    from minisim.cli import main

    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0
    assert capsys.readouterr().out == f"minisim {__version__}\n"


def test_learners_of_the_very_same_value_are_named_together():
    """With common random numbers an equal value means the same runs: the caption says why."""
    from minisim.cli.run import _alike

    value = {"mean": 26.3, "ci": [25.9, 26.7]}
    learners = {
        "q_learning": {"greedy_value": value},
        "q_lambda": {"greedy_value": {"mean": 27.0, "ci": [26.5, 27.5]}},
        "dyna_q_plus": {"greedy_value": dict(value)},
    }
    note = _alike({"learners": learners})
    assert note.startswith("; q_learning and dyna_q_plus have the same value")
    learners["dyna_q_plus"]["greedy_value"]["ci"] = [25.8, 26.7]  # the same mean is not enough
    assert _alike({"learners": learners}) == ""


def test_the_judging_caption_names_the_weekdays_of_a_weekly_household():
    """A household whose days differ is judged on the weekdays its households start on: one
    weekday from a fixed start (said so), spread over the week by seed (D-30, D-31)."""
    import datetime as dt

    from minisim.cli.run import _judged_days
    from minisim.runner.policy_value import heldout_seeds
    from minisim.scenario import load_scenario

    summary = {"seed": 5, "learners": {"q_learning": {"judged_on": {"households": 4}}}}
    fixed = load_scenario("scenarios/family-of-four.toml")
    assert 'each starting Mon 06:00 (start_day = "fixed"' in _judged_days(summary, fixed)
    by_seed = load_scenario("scenarios/family-of-four.toml", {"start_day": "by_seed"})
    days = [
        (by_seed.start + dt.timedelta(days=s % 7)).strftime("%a")
        for s in heldout_seeds(5, 4, weekly=True)
    ]
    assert _judged_days(summary, by_seed) == f", starting on {', '.join(days)}"
    assert len(set(days)) == 4  # four households, four weekdays
    assert _judged_days(summary, load_scenario(LOCKDOWN)) == ""  # every day alike: nothing
