"""The robustness study (``minisim study``): the study file's checks, the household sets, the
analysis on constructed cases, the caches (a changed world searches again, a changed learner
does not), the outputs' formats, and resuming after a kill."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim

from minisim.cli import main
from minisim.runner.backends import InlineBackend
from minisim.studies.robustness import analysis, report
from minisim.studies.robustness import oracle as study_oracle
from minisim.studies.robustness.file import StudyError, load_study, parse_study
from minisim.studies.robustness.households import Households
from minisim.studies.robustness.study import prepare, run_study
from minisim.studies.robustness.values import Values, valuing_scenario

STUDIES = Path(__file__).resolve().parent.parent / "studies"


def tiny_text(**changes: str) -> str:
    """A study small enough for a test: one world, two cells, two learners, two hours."""
    keys = {
        "name": '"tiny"',
        "learners": '["q_learning", "dyna_q_plus"]',
        "reference": '"q_learning"',
        "seeds": "2",
        "households": "2",
        "duration": '"2h"',
        "checkpoints": '"1h"',
    }
    keys.update(changes)
    head = "".join(f"{k} = {v}\n" for k, v in keys.items() if v is not None)
    return (
        head
        + f'[[world]]\nname = "literal"\nscenario = "{LOCKDOWN.as_posix()}"\n'
        + '[grid]\n"perception.user.miss_rate" = [0, 0.3]\n'
    )


def write_study(tmp_path: Path, **changes: str) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_text(**changes))
    return path


@pytest.fixture(autouse=True)
def _no_user_cache(monkeypatch):
    """A test's oracles stay in its own folder (the user cache is tested on its own)."""
    monkeypatch.setenv("MINISIM_CACHE", "off")


# ---------------------------------------------------------------- the study file


@pytest.mark.parametrize(
    ("changes", "extra", "key", "says"),
    [
        ({"colour": '"red"'}, "", "colour", "unknown key"),
        ({"reference": '"q_lambda"'}, "", "reference", "one of the study's learners"),
        ({"epsilon": "0"}, "", "epsilon", "(0, 1)"),
        ({"epsilon": "2"}, "", "epsilon", "a fraction"),
        ({"households": "1"}, "", "households", "from 2"),
        ({"checkpoints": '"3h"'}, "", "checkpoints", "past the end"),
        ({"duration": '"10min"'}, "", "duration", "warm-up"),
        ({"checkpoints": '"90min"'}, "", "checkpoints", "whole hours"),
        ({"seeds": "0"}, "", "seeds", "from 1"),
        ({}, '"perception.user.mis_rate" = [0]\n', "perception.user.mis_rate", "miss_rate"),
        ({}, '"perception.user.miss_rate" = [2]\n', "grid", "rejects"),
    ],
)
def test_a_bad_study_file_names_the_key_and_what_was_expected(changes, extra, key, says):
    text = tiny_text(**changes)
    if extra:  # replace the grid
        text = text[: text.index("[grid]")] + "[grid]\n" + extra
    with pytest.raises(StudyError) as caught:
        parse_study(text, "bad.toml")
    message = str(caught.value)
    assert "bad.toml" in message and key in message and says in message, message


def test_a_key_every_value_fails_and_a_missing_world_are_each_one_line():
    text = tiny_text()
    text = text[: text.index("[grid]")] + '[grid]\n"perception.user.mis_rate" = [0, 0.3]\n'
    with pytest.raises(StudyError) as caught:
        parse_study(text, "bad.toml")
    (line,) = str(caught.value).splitlines()
    assert line.startswith('bad.toml: grid."perception.user.mis_rate": the scenario rejects every')
    assert 'did you mean "miss_rate"?' in line
    text = tiny_text().replace(LOCKDOWN.as_posix(), "nope.toml")
    with pytest.raises(StudyError) as caught:
        parse_study(text, "bad.toml")
    (line,) = str(caught.value).splitlines()
    assert line.startswith("bad.toml: world[0].scenario: cannot use nope.toml: cannot read the")


def test_a_scenario_given_as_a_study_gets_a_hint():
    with pytest.raises(
        StudyError, match="is a scenario file, not a study: run it with minisim run"
    ):
        load_study(LOCKDOWN)


def test_an_empty_grid_is_refused_with_an_example():
    text = tiny_text()
    with pytest.raises(StudyError, match="missing or empty.*miss_rate"):
        parse_study(text[: text.index("[grid]")] + "[grid]\n", "s.toml")


def test_the_shipped_studies_load_and_have_the_documented_shape():
    quick = load_study(STUDIES / "perception-robustness-quick.toml")
    assert [w.name for w in quick.worlds] == ["literal", "calibrated"]
    assert len(quick.cells) == 4 and quick.seeds == 3 and quick.duration_ms == 24 * 3600_000
    full = load_study(STUDIES / "perception-robustness.toml")
    worlds = ["literal", "calibrated", "older-adult", "family-of-four"]
    assert [w.name for w in full.worlds] == worlds
    assert len(full.cells) == 32 and full.seeds >= 10 and full.reference == "q_learning"
    # the households with weekly routines start each household on its own weekday (D-30)
    assert {c.world for c in full.cells if c.scenario.start_day == "by_seed"} == set(worlds[2:])
    assert set(full.learners) == {"q_learning", "q_lambda", "dyna_q_plus"}
    settings = {tuple(c.settings.values()) for c in full.cells}
    assert settings == {(m, f) for m in (0, 0.03, 0.1, 0.3) for f in (0, 0.05)}


def test_bad_input_from_the_command_line_is_exit_2_and_writes_nothing(tmp_path, capsys):
    path = write_study(tmp_path, reference='"q_lambda"')
    out = tmp_path / "out"
    assert main(["study", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "reference" in err and "Traceback" not in err
    assert not out.exists()


def test_a_folder_holding_another_study_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    prepare(parse_study(tiny_text(name='"other"'), tmp_path / "a.toml"), out)
    path = write_study(tmp_path)
    assert main(["study", str(path), "--out", str(out)]) == 2
    assert "holds another study (other)" in capsys.readouterr().err
    stranger = tmp_path / "stranger"
    stranger.mkdir()
    (stranger / "notes.txt").write_text("mine")
    assert main(["study", str(path), "--out", str(stranger)]) == 2
    assert (stranger / "notes.txt").read_text() == "mine"
    # the same name from a changed file is refused too: its report would not be a resume
    prepare(parse_study(tiny_text(), tmp_path / "t.toml"), tmp_path / "mine")
    changed = write_study(tmp_path, seeds="3")
    assert main(["study", str(changed), "--out", str(tmp_path / "mine")]) == 2
    assert "from another version of its file" in capsys.readouterr().err
    assert sorted(p.name for p in stranger.iterdir()) == ["notes.txt"]


# ---------------------------------------------------------------- households


def test_the_three_household_sets_are_disjoint_stable_and_not_the_small_seeds():
    a = Households.of(0, 10, 8, 8)
    sets = [set(a.learning), set(a.search), set(a.evaluation)]
    assert sum(map(len, sets)) == 26 == len(set().union(*sets))
    assert not set().union(*sets) & set(range(1000))
    more = Households.of(0, 12, 8, 9)
    assert more.learning[:10] == a.learning and more.evaluation[:8] == a.evaluation
    assert Households.of(1, 10, 8, 8).learning != a.learning


# ---------------------------------------------------------------- the analysis


def _rows_and_values(world: str, seeds: list[int]):
    """Two learners over checkpoints 0, 1, 2 h, with policy values made up by hand: ``a``
    reaches the oracle at 1 h and stays, ``b`` gets within 0.1 of it at 2 h; both visit states
    0 and 1 only and end with the same actions there."""
    oracle, random_, p_start = "7" * 16, "random", "0" * 16
    p_a, p_b = oracle, "77" + "0" * 14  # b differs from a in states 2..15 only
    value = {oracle: 80.0, random_: 40.0, p_start: 50.0, p_b: 79.9}
    rows = []
    for i, _seed in enumerate(seeds):
        visited = [0.6, 0.4] + [0.0] * 14
        rows.append(
            {
                "seed": 1000 + i,
                "seed_index": i,
                "learners": {
                    "a": {
                        "policies": [p_start, p_a, p_a],
                        "lived": [None, 55.0, 75.0],
                        "visited": visited,
                    },
                    "b": {
                        "policies": [p_start, p_start, p_b],
                        "lived": [None, 50.0, 70.0],
                        "visited": visited,
                    },
                },
            }
        )
    values = Values(
        [
            {
                "status": "ok",
                "world": world,
                "seed": s,
                "policies": list(value),
                "values": [{"wellbeing": v} for v in value.values()],
            }
            for s in seeds
        ]
    )
    return rows, values, {"oracle": tuple([7] * 16), "random": "random"}


def test_regret_time_to_epsilon_and_paired_differences_on_a_constructed_cell():
    seeds = [11, 12, 13]
    rows, values, baselines = _rows_and_values("w", seeds)
    summary, curves = analysis.analyse_cell(
        learners=["a", "b"],
        reference="a",
        checkpoints_h=[0.0, 1.0, 2.0],
        epsilon_fraction=0.02,
        rows=rows,
        values=values,
        world="w",
        evaluation=seeds,
        baselines=baselines,
    )
    assert summary["epsilon"] == pytest.approx(0.8)  # 2 % of 80 − 40
    a, b = summary["learners"]["a"], summary["learners"]["b"]
    assert a["final_regret"] == pytest.approx(0.0) and b["final_regret"] == pytest.approx(0.1)
    # a: regret 30, 0, 0 -> area 15 point·h, within ε from 1 h; b: 30, 30, 0.1 -> 45, 2 h
    assert a["area"] == pytest.approx(15.0) and b["area"] == pytest.approx(45.05)
    assert a["time_to_eps_h"] == 1.0 and b["time_to_eps_h"] == 2.0
    d = b["paired_vs_reference"]
    assert d["final_regret"]["mean"] == pytest.approx(0.1)
    assert d["area"]["mean"] == pytest.approx(30.05)
    assert d["time_to_eps_h"]["mean"] == pytest.approx(1.0)
    assert d["time_to_eps_h"]["censored"] == 0
    assert d["probability_of_improvement"]["mean"] == pytest.approx(0.0)  # b never better
    # the final policies differ only in states nobody visits: indistinguishable
    assert a["indistinguishable_from"] == ["b"] and b["indistinguishable_from"] == ["a"]
    # ... yet their values differ (79.9 against 80): not the same runs on the evaluation
    assert a["same_runs_as"] == [] and b["same_runs_as"] == []
    lived = [c for c in curves if c["learner"] == "b" and c["checkpoint_h"] == 2.0]
    assert [c["lived_regret"] for c in lived] == pytest.approx([10.0] * 3)
    assert summary["above_oracle"] == []
    notes = report.separation_notes([{"world": "w", "settings": {}, **summary}], ["a", "b"], "w")
    assert len(notes) == 1 and "a and b" in notes[0]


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


def test_the_guide_documents_every_study_key_and_output_column():
    from minisim.studies.robustness.file import _TOP_KEYS

    guide = (Path(__file__).resolve().parent.parent / "docs" / "studies.md").read_text()
    for key in _TOP_KEYS:
        assert f"`{key}`" in guide or f"`[{key}]`" in guide or f"`[[{key}]]`" in guide, key
    for column in report.CURVE_COLUMNS:
        assert column in guide, column
    for name in (report.CELLS, report.CURVES, report.REPORT, "minisim plot DIR"):
        assert name in guide


@pytest.mark.parametrize("kind", ["study", "sweep", "calibration"])
def test_a_fifo_a_device_or_a_huge_file_is_refused_without_reading_it(kind, tmp_path):
    """A study, sweep or calibration file is read only if it is a regular file of at most a
    megabyte: a FIFO would block and /dev/zero never end."""
    import os

    from minisim.studies.calibration.file import CalibrationError, load_calibration
    from minisim.studies.sweep.file import SweepError, load_sweep

    load, error = {
        "study": (load_study, StudyError),
        "sweep": (load_sweep, SweepError),
        "calibration": (load_calibration, CalibrationError),
    }[kind]
    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    with pytest.raises(error, match="not a regular file"):
        load(fifo)
    with pytest.raises(error, match="not a regular file"):
        load("/dev/zero")
    huge = tmp_path / "huge.toml"
    huge.write_text("# " + "x" * (1 << 20))
    with pytest.raises(error, match="over 1 MB"):
        load(huge)
    with pytest.raises(error, match=f"cannot read the {kind} file: No such file"):
        load(tmp_path / "missing.toml")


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


def test_the_best_constant_and_learner_finals_are_raced_as_the_oracles_options(house):
    """raced_best (D-23): with a margin nobody falls below it is the exact argmax of the
    means over the search households; with the study's margin a candidate stops only where
    it is that far behind the best so far, and the winner is the best of those that went on."""
    import attrs

    from minisim.model.config import Metrics
    from minisim.model.spaces import N_ACTIONS, N_STATES
    from minisim.runner.keys import scenario_digest
    from minisim.runner.policy_value import run_here
    from minisim.studies.robustness.values import raced_best, value_all

    scenario = attrs.evolve(house, duration_ms=40 * 60_000)
    scenario = valuing_scenario(
        attrs.evolve(scenario, metrics=Metrics(sample_ms=10_000, warmup_ms=300_000))
    )
    world, seeds = scenario_digest(scenario), [11, 12, 13, 14]
    constants = [(a,) * N_STATES for a in range(N_ACTIONS)]
    exact = Values()
    value_all(exact, scenario, constants, seeds, run_here)
    best = max(constants, key=lambda p: exact.mean(world, seeds, p))
    assert raced_best(Values(), scenario, constants, seeds, run_here, race=1e9) == best
    raced = Values()
    winner = raced_best(raced, scenario, constants, seeds, run_here, race=2.0)
    went_on = [p for p in constants if all(raced.has(world, s, p) for s in seeds)]
    assert winner == max(went_on, key=lambda p: raced.mean(world, seeds, p))
    stopped = [p for p in constants if p not in went_on]
    assert stopped  # the behaviours that fail where nobody is do not go on
    for p in stopped:
        k = sum(raced.has(world, s, p) for s in seeds)
        top = max(
            raced.mean(world, seeds[:k], q) for q in constants if raced.has(world, seeds[k - 1], q)
        )
        assert (
            raced.mean(world, seeds[:k], p) < top - min(2.0, max(2.0 / 2 ** (k - 1), 0.5)) + 1e-12
        )


def test_trend_notes_say_how_regret_and_value_move_and_why_regret_can_fall():
    from minisim.studies.robustness.report import trend_notes

    def cell(miss, oracle, regret):
        return {
            "world": "w",
            "settings": {"perception.user.miss_rate": miss},
            "oracle": {"value": oracle},
            "learners": {"a": {"final_regret": regret}},
        }

    falling = [cell(0, 40.0, 10.0), cell(0.1, 37.0, 9.0), cell(0.3, 34.0, 7.0)]
    notes = trend_notes(falling, "w", ["a"])
    assert "40.0 → 34.0" in notes[0] and "a 10.0 → 7.0 (30.0 → 27.0)" in notes[0]
    assert len(notes) == 2 and "each cell's own oracle" in notes[1]
    assert notes[1].endswith("the oracle's value fell, a's value fell less.")
    # a learner whose value rose as the oracle's fell (a new user's Q(lambda)): said so
    gaining = [cell(0, 39.0, 7.1), cell(0.3, 34.0, 1.7)]  # value 31.9 -> 32.3
    assert trend_notes(gaining, "w", ["a"])[1].endswith("fell, a's value rose.")
    rising = [cell(0, 85.0, 0.5), cell(0.3, 85.0, 4.7)]
    assert len(trend_notes(rising, "w", ["a"])) == 1  # no fall to explain
    assert trend_notes(rising[:1], "w", ["a"]) == []  # one setting: no trend
