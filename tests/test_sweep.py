"""minisim sweep: sweep files, seeds, the process pool and Dask, resuming, failures, plots.

Real SimPy runs in real worker processes writing real files; runs are short (6 h to 1 day of
simulated time) and few.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import attrs
import numpy as np
import pytest
from conftest import LOCKDOWN, run_minisim

from minisim import cli
from minisim.model.spaces import BEHAVIOURS
from minisim.runner import backends as bk
from minisim.runner import executor as ex
from minisim.runner import results as rf
from minisim.studies.sweep import plot as sweep_plot
from minisim.studies.sweep import runs as sw
from minisim.studies.sweep.file import SweepError, load_sweep, parse_sweep, run_seeds

ROOT = Path(__file__).resolve().parent.parent
SHIPPED = ROOT / "scenarios" / "sweeps"

#: Two cells x three seeds of a 6-hour twins run: about 0.1 s each.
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

#: The second cell cannot run: a log-normal wait with sigma 5000 overflows math.exp at its first
#: draw above |z| = 0.142. The loader accepts it (sigma >= 0); the run raises OverflowError.
FAILING = f"""
name = "failing"
scenario = "{LOCKDOWN}"
seeds = 2

[set]
duration = "6h"

[grid]
"model.behaviours.wait.duration" = [
    {{ dist = "lognormal", median = "10s", sigma = 0.4 }},
    {{ dist = "lognormal", median = "10s", sigma = 5 }},
]

[labels]
"model.behaviours.wait.duration" = ["sane", "wild"]
"""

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

_UNSTABLE = ("wall_seconds", "sim_wall_seconds", "cpu_seconds", "attempts")


def _write(folder: Path, text: str, name: str = "sweep.toml") -> Path:
    path = folder / name
    path.write_text(text)
    return path


def _flat(text: str) -> str:
    """Output as one line: rich wraps it at the terminal's width."""
    return " ".join(text.split())


def _rows(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _comparable(rows: list[dict]) -> list[dict]:
    """The rows by run key, without what depends on the machine (wall times, attempts)."""
    out = [{k: v for k, v in row.items() if k not in _UNSTABLE} for row in rows]
    return sorted(out, key=lambda r: r["run"])


def _run_api(sweep_path: Path | sw.Sweep, out: Path, workers: int) -> ex.Outcome:
    sweep = sweep_path if isinstance(sweep_path, sw.Sweep) else load_sweep(sweep_path)
    results = rf.ResultsFile.open(out / sw.RESULTS, [r.key for r in sweep.runs()], resume=False)
    try:
        return sw.run_sweep(sweep, results, bk.ProcessBackend(workers))
    finally:
        results.close()


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, Path]:
    """The small sweep run once on a pool of two processes: (sweep file, results folder)."""
    folder = tmp_path_factory.mktemp("small")
    path = _write(folder, SMALL)
    outcome = _run_api(path, folder / "pool", workers=2)
    assert (outcome.ran, outcome.errors, outcome.interrupted) == (6, 0, False)
    return path, folder / "pool"


@pytest.fixture(scope="module")
def medium(tmp_path_factory) -> tuple[Path, list[dict]]:
    """The medium sweep run once, uninterrupted: (sweep file, its rows)."""
    folder = tmp_path_factory.mktemp("medium")
    path = _write(folder, MEDIUM)
    _run_api(path, folder / "clean", workers=2)
    return path, _rows(folder / "clean" / sw.RESULTS)


# --------------------------------------------------------------------------------------------
# Sweep files and seeds


def test_shipped_sweeps_are_valid_and_as_documented():
    # the perception grid is a study now (studies/perception-robustness.toml)
    assert not (SHIPPED / "perception-robustness.toml").exists()
    routines = load_sweep(SHIPPED / "household-routines.toml")
    assert routines.scenario_path.resolve() == LOCKDOWN
    assert routines.seeds >= 20
    assert any(a.path.startswith("person[") for a in routines.axes)
    assert "office hours" in routines.axes[1].labels
    documented = (SHIPPED / "README.md").read_text()
    for key in ("name", "description", "scenario", "seeds", "seed", "learners", "mode"):
        assert f"`{key}`" in documented
    for table in ("[set]", "[grid]", "[labels]"):
        assert table in documented


def test_every_seed_index_has_one_spawned_seed_shared_by_every_cell(tmp_path):
    sweep = load_sweep(_write(tmp_path, SMALL))
    children = np.random.SeedSequence(0).spawn(3)
    expected = [int(c.generate_state(1, np.uint64)[0]) >> 1 for c in children]
    assert list(sweep.run_seeds) == expected
    assert len(set(expected)) == 3
    runs = sweep.runs()
    assert len(runs) == len({r.key for r in runs}) == 6
    for run in runs:  # common random numbers: seed index i is the same run seed in every cell
        assert run.seed == expected[run.seed_index]
    # More seeds keep the earlier ones (and so the earlier runs' keys); another root does not.
    assert run_seeds(0, 5)[:3] == sweep.run_seeds
    assert not set(run_seeds(1, 3)) & set(sweep.run_seeds)
    # The same file gives the same plan, whatever it is called.
    again = load_sweep(_write(tmp_path, SMALL, "copy.toml"))
    assert [r.key for r in again.runs()] == [r.key for r in runs]


BAD_FILES = [
    ("seeds = 0\n", "seeds", "expected an integer from 1 to 100,000"),
    ("seeds = 2\nsedes = 3\n", "sedes", 'did you mean "seeds"'),
    ('seeds = 2\nmode = "twin"\n', "mode", '"shared", "twins"'),
    (
        'seeds = 2\n[grid]\n"perception.user.miss_rat" = [0, 0.1]\n',
        'grid."perception.user.miss_rat": the scenario rejects every value',
        'did you mean "miss_rate"',
    ),
    (
        'seeds = 2\n[grid]\n"perception.user.miss_rate" = [0, 1.5]\n',
        'grid."perception.user.miss_rate"[1]',
        "expected a number in [0, 1)",
    ),
    ('seeds = 2\n[grid]\n"model.effects" = "add"\n', 'grid."model.effects"', "array of values"),
    (
        'seeds = 2\n[set]\n"learners.q_learning.lam" = 0.5\n',
        'set."learners.q_learning.lam"',
        "rejects this override",
    ),
    (
        'seeds = 2\n[grid]\n"metrics.window" = ["1h", "3d"]\nduration = ["1d", "5d"]\n',
        "grid",
        "metrics.window = 3d, duration = 1d",
    ),
    (
        'seeds = 2\n[grid]\n"perception.user.miss_rate" = [0, 0.0]\n',
        'grid."perception.user.miss_rate"[1]',
        "the same value as [0]",
    ),
    (
        'seeds = 2\n[grid]\n"duration" = ["1d"]\n[labels]\nduration = ["a", "b"]\n',
        'labels."duration"',
        "array of 1",
    ),
]


@pytest.mark.parametrize(("body", "key", "message"), BAD_FILES)
def test_a_bad_sweep_file_is_a_located_error_exit_2_and_nothing_written(
    tmp_path, capsys, body, key, message
):
    path = _write(tmp_path, f'scenario = "{LOCKDOWN}"\n' + body)
    with pytest.raises(SweepError) as caught:
        load_sweep(path)
    lines = str(caught.value).splitlines()
    assert any(line.startswith(f"{path}: {key}: ") and message in line for line in lines), lines
    out = tmp_path / "out"
    assert cli.main(["sweep", str(path), "--out", str(out)]) == cli.EXIT_USAGE
    err = capsys.readouterr().err
    assert str(path.name) in err and "Traceback" not in err
    assert not out.exists()


@pytest.mark.slow
def test_bad_sweep_files_from_the_command_line(tmp_path):
    """As a user sees it: the file, the key, no traceback, exit 2, nothing written."""
    bad = _write(tmp_path, 'scenario = "missing.toml"\nseeds = 2\n[grid\n', "broken.toml")
    p = run_minisim("sweep", bad, cwd=tmp_path)
    assert p.returncode == 2
    assert "broken.toml:3:" in p.stderr and "invalid TOML" in p.stderr
    missing = _write(tmp_path, 'scenario = "missing.toml"\nseeds = 2\n', "missing-base.toml")
    p = run_minisim("sweep", missing, cwd=tmp_path)
    assert p.returncode == 2
    assert "missing-base.toml: scenario: cannot use" in _flat(p.stderr)
    assert "Traceback" not in p.stderr
    assert not (tmp_path / "sweeps").exists()


# --------------------------------------------------------------------------------------------
# Running


@pytest.mark.slow
def test_pool_and_dask_give_the_same_rows(small, tmp_path):
    path, pool = small
    p = run_minisim(
        "sweep", path, "--dask", "local", "--workers", 2, "--out", tmp_path / "dask", cwd=tmp_path
    )
    assert p.returncode == 0, p.stderr
    dask_rows = _rows(tmp_path / "dask" / sw.RESULTS)
    pool_rows = _rows(pool / sw.RESULTS)
    assert len(dask_rows) == 6
    assert _comparable(dask_rows) == _comparable(pool_rows)


@pytest.mark.slow
def test_the_same_sweep_file_gives_the_same_results(small, tmp_path):
    path, pool = small
    _run_api(path, tmp_path / "again", workers=1)  # another worker count, another order
    rows = _rows(tmp_path / "again" / sw.RESULTS)
    assert _comparable(rows) == _comparable(_rows(pool / sw.RESULTS))
    row = rows[0]
    assert row["status"] == "ok" and row["error"] is None
    assert set(row["learners"]) == {"q_learning", "q_lambda", "dyna_q_plus"}
    figures = row["learners"]["dyna_q_plus"]
    assert {"policy_agreement", "wrong_states", "convergence_steps_mean", "mse_mean"} <= set(
        figures
    )
    assert set(figures["wellbeing"]) == {"first", "last"}  # twins: each learner's own robot
    assert row["wall_seconds"] > 0
    assert "q_table" not in figures


@pytest.mark.slow
def test_more_seeds_keep_the_earlier_runs_and_resume_runs_only_the_new(small, tmp_path):
    path, pool = small
    fewer = _write(tmp_path, SMALL.replace("seeds = 3", "seeds = 1"))
    _run_api(fewer, tmp_path / "out", workers=2)
    sweep = load_sweep(path)
    results = rf.ResultsFile.open(
        tmp_path / "out" / sw.RESULTS, [r.key for r in sweep.runs()], resume=True
    )
    try:
        outcome = sw.run_sweep(sweep, results, bk.ProcessBackend(2))
    finally:
        results.close()
    assert (outcome.already, outcome.ran) == (2, 4)
    rows = _rows(tmp_path / "out" / sw.RESULTS)
    assert _comparable(rows) == _comparable(_rows(pool / sw.RESULTS))


@pytest.mark.slow
def test_a_failing_cell_is_recorded_and_the_sweep_goes_on(tmp_path):
    """A run that raises becomes an error row and the sweep goes on. The checker refuses what
    would crash a run (sigma above 5), so the failing cell's scenario is built through the
    Python API, as a script could build it: the wait behaviour's sigma set to 5000."""
    sweep = load_sweep(_write(tmp_path, FAILING))
    sane, wild = sweep.cells
    wait = BEHAVIOURS.index("wait")
    model = wild.scenario.model
    behaviours = list(model.behaviours)
    duration = attrs.evolve(behaviours[wait].duration, sigma=5000.0)
    behaviours[wait] = attrs.evolve(behaviours[wait], duration=duration)
    broken = attrs.evolve(model, behaviours=tuple(behaviours))
    wild = attrs.evolve(wild, scenario=attrs.evolve(wild.scenario, model=broken))
    sweep = attrs.evolve(sweep, cells=(sane, wild))
    outcome = _run_api(sweep, tmp_path / "out", workers=2)
    assert (outcome.ran, outcome.errors, outcome.interrupted) == (4, 2, False)
    rows = _rows(tmp_path / "out" / sw.RESULTS)
    by_cell = {}
    for row in rows:
        by_cell.setdefault(row["cell"], []).append(row)
    assert all(r["status"] == "ok" for r in by_cell[sane.index])
    for row in by_cell[wild.index]:
        assert row["status"] == "error"
        assert row["error"].startswith("OverflowError")
        assert "Traceback" in row["traceback"]
        assert row["attempts"] == 1  # an error of the run itself is not retried
    curves = sweep_plot.robustness(sweep, rows)
    assert curves[0].ok == (2, 0) and curves[0].failed == (0, 2)


def test_a_sweep_asking_for_a_crashing_value_is_refused_before_any_run(tmp_path):
    path = _write(tmp_path, FAILING.replace("sigma = 5 }", "sigma = 5000 }"))
    with pytest.raises(SweepError, match=r"sigma: expected a number in \[0, 5\]"):
        load_sweep(path)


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
def test_existing_results_are_not_overwritten_and_resume_runs_nothing_new(small, tmp_path):
    path, pool = small
    before = (pool / sw.RESULTS).read_bytes()
    p = run_minisim("sweep", path, "--out", pool, cwd=tmp_path)
    assert p.returncode == 2
    assert "already holds results" in _flat(p.stderr) and "--resume" in p.stderr
    assert (pool / sw.RESULTS).read_bytes() == before
    # Another sweep's results are not continued either.
    other = _write(tmp_path, SMALL.replace('"6h"', '"7h"'), "other.toml")
    p = run_minisim("sweep", other, "--out", pool, "--resume", cwd=tmp_path)
    assert p.returncode == 2 and "does not plan" in _flat(p.stderr)
    assert (pool / sw.RESULTS).read_bytes() == before


@pytest.mark.slow
def test_plot_draws_robustness_curves_and_prints_the_table(small, tmp_path):
    path, pool = small
    out = tmp_path / "plot"
    out.mkdir()
    (out / sw.RESULTS).write_bytes((pool / sw.RESULTS).read_bytes())
    p = run_minisim("sweep", path, "--out", out, "--resume", "--plot", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "0 new, 6 already there" in _flat(p.stdout)
    assert "perception.user.miss_rate" in p.stdout and "dyna_q_plus" in p.stdout
    png = out / "robustness-perception-user-miss_rate.png"
    from PIL import Image

    with Image.open(png) as image:
        assert image.format == "PNG" and image.width > 600 and image.height > 300
        pixels = np.asarray(image.convert("RGB"), dtype=float)
    not_white = (pixels < 240).any(axis=2).mean()
    assert 0.02 < not_white < 0.9  # axes, lines and text: neither blank nor a solid block
    assert len(np.unique(pixels.reshape(-1, 3), axis=0)) > 20  # the learners' colours
    data = json.loads((out / "robustness.json").read_text())
    rows = _rows(pool / sw.RESULTS)
    # A point is the mean over the seeds (one axis: no other cells to average first).
    point = next(c for c in data[0]["curves"] if c["series"] == "q_learning")["points"][0]
    agreements = [
        r["learners"]["q_learning"]["policy_agreement"]
        for r in rows
        if r["overrides"]["perception.user.miss_rate"] == 0
    ]
    assert point["mean"] == pytest.approx(sum(agreements) / 3) and point["n"] == 3


def _greedy_means(rows, lid, miss_rate, key="greedy_value"):
    return [
        r["learners"][lid][key]["mean"]
        for r in rows
        if r["overrides"]["perception.user.miss_rate"] == miss_rate
    ]


@pytest.mark.slow
def test_plots_and_tables_show_the_rows_greedy_values_and_regret_when_given(small, tmp_path):
    from rich.console import Console

    from minisim.measure.metrics import mean_ci

    path, pool = small
    sweep = load_sweep(path)
    rows = _rows(pool / sw.RESULTS)
    curves = sweep_plot.robustness(sweep, rows)
    assert sweep_plot.shown(curves) == ["agreement", "late_wellbeing", "greedy_value"]
    (ac,) = curves
    console = Console(record=True, width=250)
    for table in sweep_plot.tables(sweep, curves):
        console.print(table)
    text = console.export_text()
    assert "greedy value" in text and "regret" not in text
    # Three seeds a point: the caption says how wide such CIs are.
    words = " ".join(text.split())
    assert "from 3 seeds a 95 % CI (Student's t, 2 degrees of freedom) is wide" in words
    for lid in ("q_learning", "q_lambda", "dyna_q_plus"):
        for j, miss in enumerate((0, 0.3)):
            greedy = _greedy_means(rows, lid, miss)
            mean, (low, high) = mean_ci(greedy)
            point = ac.curves["greedy_value", lid][j]
            assert (point.mean, point.low, point.high, point.n) == pytest.approx(
                (mean, low, high, 3)
            )
            assert sweep_plot._fmt(point) in text
    made = sweep_plot.plot(sweep, curves, tmp_path / "plain")
    data = json.loads((tmp_path / "plain" / "robustness.json").read_text())
    plotted = {(c["metric"], c["series"]): c["points"] for c in data[0]["curves"]}
    assert plotted["greedy_value", "q_lambda"][1]["mean"] == pytest.approx(
        sum(_greedy_means(rows, "q_lambda", 0.3)) / 3
    )
    from PIL import Image

    with Image.open(made[0]) as image:
        one_row = image.size
    # Rows that carry regret and oracle agreement (runs given an oracle) get their panels too.
    judged = json.loads(json.dumps(rows))
    for k, row in enumerate(judged):
        for entry in row["learners"].values():
            entry["regret"] = {"mean": 1.0 + k, "ci": [0.0, 2.0 + k]}
            entry["oracle_agreement"] = k % 4
    curves = sweep_plot.robustness(sweep, judged)
    assert sweep_plot.shown(curves)[3:] == ["regret", "oracle_agreement"]
    regret = curves[0].curves["regret", "dyna_q_plus"][0]
    assert regret.mean == pytest.approx(sum(_greedy_means(judged, "dyna_q_plus", 0, "regret")) / 3)
    console = Console(record=True, width=300)
    for table in sweep_plot.tables(sweep, curves):
        console.print(table)
    assert "oracle agreement" in console.export_text()
    made = sweep_plot.plot(sweep, curves, tmp_path / "judged")
    with Image.open(made[0]) as image:
        assert image.size[1] > one_row[1]  # a second row of panels
    data = json.loads((tmp_path / "judged" / "robustness.json").read_text())
    assert {c["metric"] for c in data[0]["curves"]} == set(sweep_plot.METRICS)


@pytest.mark.slow
def test_trace_keeps_each_runs_trace_and_summary(tmp_path):
    path = _write(tmp_path, SMALL.replace("seeds = 3", "seeds = 1"))
    p = run_minisim("sweep", path, "--out", tmp_path / "out", "--trace", "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    rows = _rows(tmp_path / "out" / sw.RESULTS)
    assert len(rows) == 2
    for row in rows:
        trace = Path(row["trace"])
        assert trace.parent == (tmp_path / "out" / "traces").resolve()
        assert trace.name == f"{row['run']}.mcap" and trace.stat().st_size > 1000
        summary = json.loads(Path(row["trace"] + ".summary.json").read_text())
        assert summary["seed"] == row["seed"] and "q_table" in summary["learners"]["q_learning"]


def test_parse_sweep_reads_toml_dotted_keys_as_paths(tmp_path):
    text = f'scenario = "{LOCKDOWN}"\nseeds = 1\n[grid]\nperception.user.miss_rate = [0, 0.1]\n'
    sweep = parse_sweep(text, tmp_path / "dotted.toml")
    assert [a.path for a in sweep.axes] == ["perception.user.miss_rate"]
    assert sweep.name == "dotted"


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
