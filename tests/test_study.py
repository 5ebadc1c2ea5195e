"""The robustness study (``minisim study``) run whole: its outputs' formats, the oracle against
the baselines, the caches (a rerun, a changed learner or world, the user cache), the plots, and
resuming after a kill or Ctrl-C."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import run_minisim
from study_helpers import tiny_text, write_study

from minisim.runner.backends import InlineBackend
from minisim.studies.robustness import oracle as study_oracle
from minisim.studies.robustness import report
from minisim.studies.robustness.file import load_study, parse_study
from minisim.studies.robustness.households import Households
from minisim.studies.robustness.study import prepare, run_study
from minisim.studies.robustness.values import valuing_scenario

#: A test's oracles stay in its own folder (the user cache is tested on its own).
pytestmark = pytest.mark.usefixtures("no_user_cache")


# ---------------------------------------------------------------- a whole study


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    """The tiny study run once in this process (inline backend)."""
    import os

    os.environ["MINISIM_CACHE"] = "off"
    tmp = tmp_path_factory.mktemp("study")
    path = write_study(tmp)
    study = load_study(path)
    out = tmp / "out"
    prepare(study, out)
    result = run_study(study, out, InlineBackend())
    report.write(out, study, result, command="minisim study tiny.toml", digest="d")
    return study, out, result


def test_cells_json_and_curves_csv_have_the_documented_keys(finished):
    study, out, _ = finished
    cells = json.loads((out / report.CELLS).read_text())
    assert [(c["world"], c["cell"]) for c in cells] == [("literal", 0), ("literal", 1)]
    for c in cells:
        assert {"world", "cell", "settings", "oracle", "baselines", "learners"} <= c.keys()
        assert {"value", "ci", "policy", "search_seeds", "evaluation_seeds", "restarts"} <= c[
            "oracle"
        ].keys()
        assert set(c["baselines"]) == {"random", "best_constant", "paper", "oracle"}
        assert all({"value", "ci"} <= b.keys() for b in c["baselines"].values())
        for entry in c["learners"].values():
            assert {
                "final_regret",
                "final_regret_ci",
                "area",
                "time_to_eps_h",
                "paired_vs_reference",
                "visited",
                "indistinguishable_from",
            } <= entry.keys()
        assert set(c["learners"]["dyna_q_plus"]["paired_vs_reference"]) >= {
            "final_regret",
            "area",
            "time_to_eps_h",
        }
        # the three household sets, disjoint
        assert not set(c["oracle"]["search_seeds"]) & set(c["oracle"]["evaluation_seeds"])
    with open(out / report.CURVES, newline="") as f:
        rows = list(csv.DictReader(f))
    assert list(rows[0]) == [*report.CURVE_COLUMNS, "perception.user.miss_rate"]
    # cells × learners × seeds × checkpoints (0, 1 and 2 h)
    assert len(rows) == 2 * 2 * 2 * 3
    for r in rows:
        oracle = next(c for c in cells if c["cell"] == int(r["cell"]))["oracle"]["value"]
        assert float(r["policy_regret"]) == pytest.approx(oracle - float(r["greedy_value"]))
    text = (out / report.REPORT).read_text()
    assert "minisim study tiny.toml" in text and "| miss_rate=0.3 |" in text


def test_the_oracle_is_never_below_a_baseline_or_a_learner_beyond_its_ci(finished):
    _, out, _ = finished
    for c in json.loads((out / report.CELLS).read_text()):
        oracle, (_, high) = c["oracle"]["value"], c["oracle"]["ci"]
        half = high - oracle
        for name, b in c["baselines"].items():
            assert b["value"] <= oracle + half, (c["settings"], name)
        assert c["above_oracle"] == []
        # every restart ends at or below the winner on the search households
        assert all(
            r["search_value"] <= c["oracle"]["search_value"] + 1e-9 for r in c["oracle"]["restarts"]
        )


def test_a_rerun_reuses_every_unit_and_gives_the_same_cells(finished):
    study, out, result = finished
    units = []
    again = run_study(
        study,
        out,
        InlineBackend(),
        progress=__import__("minisim.studies.robustness.study", fromlist=["Progress"]).Progress(
            on_unit=units.append
        ),
    )
    assert units == []
    assert again["cells"] == result["cells"] and again["curves"] == result["curves"]


def test_a_changed_learner_keeps_the_oracle_and_a_changed_world_searches_again(tmp_path):
    base = load_study(write_study(tmp_path))
    other_learner = parse_study(
        tiny_text(learners='["q_learning", "q_lambda"]'), tmp_path / "tiny.toml"
    )
    text = tiny_text()
    other_world = parse_study(text.replace("[0, 0.3]", "[0.05, 0.3]"), tmp_path / "tiny.toml")
    seeds = Households.of(0, 2, 2, 2).search

    def key(study, i):
        return study_oracle.cache_key(valuing_scenario(study.cells[i].scenario), seeds)

    assert key(base, 0) == key(other_learner, 0) and key(base, 1) == key(other_learner, 1)
    assert key(base, 0) != key(other_world, 0)  # miss_rate 0 -> 0.05
    assert key(base, 1) == key(other_world, 1)  # both 0.3: the same world
    assert key(base, 0) != key(base, 1)


@pytest.mark.slow
def test_the_user_cache_gives_a_later_study_the_climbs_already_made(tmp_path, monkeypatch):
    cache = tmp_path / "cache"
    monkeypatch.setenv("MINISIM_CACHE", str(cache))
    first = load_study(write_study(tmp_path))
    prepare(first, tmp_path / "a")
    a = run_study(first, tmp_path / "a", InlineBackend())
    assert all(c["oracle"]["climbs_from_cache"] == 0 for c in a["cells"])
    assert len(list((cache / "oracles").glob("*.json"))) == 2
    # another study, another learner, another folder: the same worlds
    second = parse_study(
        tiny_text(name='"tiny2"', learners='["q_learning", "q_lambda"]'), tmp_path / "t.toml"
    )
    prepare(second, tmp_path / "b")
    b = run_study(second, tmp_path / "b", InlineBackend())
    for ca, cb in zip(a["cells"], b["cells"], strict=True):
        assert cb["oracle"]["climbs_from_cache"] >= 2  # paper, best constant at least
        reused = {r["start"] for r in ca["oracle"]["restarts"]} & {
            r["start"] for r in cb["oracle"]["restarts"]
        }
        assert reused
    # the first study again in a third folder: every climb comes from the cache, and the folder
    # keeps them all the same (it reruns from its own files, whatever becomes of the cache)
    prepare(first, tmp_path / "c")
    c = run_study(first, tmp_path / "c", InlineBackend())
    kept = {}
    for path in (tmp_path / "c" / "oracles").glob("*.json"):
        kept.update(json.loads(path.read_text())["climbs"])
    for cell in c["cells"]:
        starts = {r["start"] for r in cell["oracle"]["restarts"]}
        assert cell["oracle"]["climbs_from_cache"] == len(starts)
        assert starts <= set(kept)


def test_plot_draws_a_finished_study_again_and_refuses_other_folders(finished, tmp_path):
    _, out, _ = finished
    p = run_minisim("plot", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    names = sorted(f.name for f in (out / "figures").iterdir())
    assert names == [
        "learning-curves-literal.png",
        "regret-vs-perception-user-miss_rate.png",
        "time-to-eps-vs-perception-user-miss_rate.png",
    ]
    assert all((out / "figures" / n).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for n in names)
    empty = tmp_path / "empty"
    empty.mkdir()
    p = run_minisim("plot", empty, cwd=tmp_path)
    assert p.returncode == 2 and "a folder, not a study's" in p.stderr, p.stderr
    assert "Traceback" not in p.stderr
    (empty / "study.json").write_text("{}")  # a study that has not finished
    p = run_minisim("plot", empty, cwd=tmp_path)
    assert p.returncode == 2 and "not a finished study's folder yet" in p.stderr, p.stderr


def _study_under_way(path: Path, out: Path, rows: int, *options: str) -> subprocess.Popen:
    """``minisim study`` started in the background, once ``values.jsonl`` holds ``rows``."""
    import os

    proc = subprocess.Popen(
        [sys.executable, "-m", "minisim", "study", str(path), "--out", str(out), *options],
        cwd=path.parent,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "MINISIM_CACHE": "off"},
    )
    values = out / "values.jsonl"
    deadline = time.monotonic() + 90
    while not (values.exists() and values.read_text().count("\n") >= rows):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    return proc


@pytest.mark.slow
def test_killed_then_rerun_finishes_every_unit_exactly_once(tmp_path):
    path = write_study(tmp_path)
    out = tmp_path / "out"
    proc = _study_under_way(path, out, 20, "--workers", "2", "--quiet")
    values = out / "values.jsonl"
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    kept = values.read_text().count("\n")
    p = run_minisim("study", path, "--out", out, "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    for name in ("runs.jsonl", "values.jsonl"):
        keys = [json.loads(line)["run"] for line in (out / name).read_text().splitlines()]
        assert len(keys) == len(set(keys)), name
    assert values.read_text().count("\n") > kept
    # the same cells as a study never killed
    clean = tmp_path / "clean"
    p = run_minisim("study", path, "--out", clean, "--quiet", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert json.loads((out / "cells.json").read_text()) == json.loads(
        (clean / "cells.json").read_text()
    )


@pytest.mark.slow
def test_ctrl_c_stops_with_130_and_a_rerun_continues(tmp_path):
    path = write_study(tmp_path)
    out = tmp_path / "out"
    proc = _study_under_way(path, out, 10, "--quiet")
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "rerun the same command" in stdout and "Traceback" not in stderr
    p = run_minisim("study", path, "--out", out, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "final regret" in p.stdout and (out / "report.md").exists()


@pytest.mark.slow
def test_dask_gives_the_same_study_as_the_process_pool(tmp_path):
    pytest.importorskip("dask.distributed")
    path = write_study(tmp_path)
    outs = {}
    for name, options in (("pool", ["--workers", "2"]), ("dask", ["--dask", "local"])):
        outs[name] = tmp_path / name
        p = run_minisim("study", path, "--out", outs[name], "--quiet", *options, cwd=tmp_path)
        assert p.returncode == 0, p.stderr
    for name in (report.CELLS, report.CURVES):
        assert (outs["pool"] / name).read_bytes() == (outs["dask"] / name).read_bytes(), name
