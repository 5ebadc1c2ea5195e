"""minisim sweep run: the process pool and Dask give the same rows, more seeds resume the
earlier runs, a failing cell is recorded, results are not overwritten, plots and tables, traces.

Real SimPy runs in real worker processes writing real files; runs are short (6 h of simulated
time) and few.
"""

from __future__ import annotations

import json
from pathlib import Path

import attrs
import numpy as np
import pytest
from conftest import LOCKDOWN, run_minisim
from sweep_helpers import SMALL, _comparable, _flat, _rows, _run_api, _write

from minisim.model.spaces import BEHAVIOURS
from minisim.runner import backends as bk
from minisim.runner import results as rf
from minisim.studies.sweep import plot as sweep_plot
from minisim.studies.sweep import runs as sw
from minisim.studies.sweep.file import SweepError, load_sweep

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


@pytest.fixture(scope="module")
def small(tmp_path_factory) -> tuple[Path, Path]:
    """The small sweep run once on a pool of two processes: (sweep file, results folder)."""
    folder = tmp_path_factory.mktemp("small")
    path = _write(folder, SMALL)
    outcome = _run_api(path, folder / "pool", workers=2)
    assert (outcome.ran, outcome.errors, outcome.interrupted) == (6, 0, False)
    return path, folder / "pool"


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
