"""``minisim calibrate``: the search recovers a known parameter, is deterministic and resumable,
its pure parts (gap, Pareto front, choice) match hand calculations, and bad files are refused.

Real runs throughout (the lockdown house, shortened): the in-process runner below calls each task
as a worker would; the CLI test uses the real process pool.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from minisim.cli import main
from minisim.cli.calibrate import PRODUCTS
from minisim.scenario import load_scenario
from minisim.studies.calibration import fit as cb
from minisim.studies.calibration.file import CalibrationError, load_calibration, parse_calibration
from minisim.studies.calibration.frontier import frontier

ROOT = Path(__file__).resolve().parent.parent
LOCKDOWN = ROOT / "scenarios/lockdown-house.toml"
KNOWN_MS = 500


def in_process(tasks):
    return [t() for t in tasks]


def _file(tmp_path: Path, body: str, name: str = "cal.toml") -> Path:
    path = tmp_path / name
    path.write_text(f'scenario = "{LOCKDOWN}"\n' + body)
    return path


DRIFT = '[parameters."model.drift_per"]\nlow = "0.2s"\nhigh = "1s"\n'
NAIVE = '[targets]\nclaims = ["fig8a_naive"]\n'
SHORT = """
[set]
duration = "3h"
"metrics.window" = "1h"
"""


def _known_mean(seeds: range) -> float:
    """Fig. 8a's figure (mean first-window wellbeing) at drift_per = KNOWN_MS on ``seeds``."""
    from minisim import runner
    from minisim.studies.reproduction.reproduce import claims

    scenario = load_scenario(
        LOCKDOWN,
        {"duration": "3h", "metrics.window": "1h", "model.drift_per": f"{KNOWN_MS}ms"},
    )
    summaries = [runner.execute(runner.RunSpec(scenario, s, judge=False)).summary for s in seeds]
    (row,) = [r for r in claims(summaries, "known") if r["id"] == "fig8a_naive"]
    return row["ours_mean"]


@pytest.mark.slow
def test_the_search_recovers_a_known_time_base(tmp_path: Path) -> None:
    """Targets generated at drift_per = 500 ms (the same households: CRN); the search over
    0.2-1 s finds it within 25 ms (5 %), the stated tolerance: first-hour wellbeing rises about
    0.05 per ms there, so the ±0.5 band pins the mean to about ±10 ms, and Nelder–Mead's
    tolerance and the seeds' discrete events add the rest."""
    m = _known_mean(range(3))
    path = _file(
        tmp_path,
        SHORT
        + f"""
[parameters."model.drift_per"]
low = "0.2s"
high = "1s"
[targets]
claims = ["fig8a_naive"]
bands = {{ fig8a_naive = [{m - 0.5}, {m + 0.5}] }}
[search]
seeds = 3
initial = 4
budget = 16
""",
    )
    found = cb.calibrate(load_calibration(path), in_process)
    best = found["best"]["values"]["model.drift_per"]
    assert abs(best - KNOWN_MS) <= 25, (best, [p["values"] for p in found["points"]])
    point = found["points"][found["best"]["index"]]
    assert point["targets"]["fig8a_naive"]["gap"] == 0.0
    assert found["refinement"]["ran"]
    assert {p["stage"] for p in found["points"]} == {"design", "nelder-mead"}


@pytest.mark.slow
def test_the_calibration_is_deterministic(tmp_path: Path) -> None:
    path = _file(
        tmp_path,
        SHORT
        + """
[parameters."model.drift_per"]
low = "0.3s"
high = "0.8s"
[parameters."model.duration_scale"]
low = 0.5
high = 2.0
log = true
[targets]
claims = ["fig8a_naive"]
bands = { fig8a_naive = "50-55" }
[search]
seeds = 2
initial = 4
budget = 8
""",
    )
    cal = load_calibration(path)
    a, b = cb.calibrate(cal, in_process), cb.calibrate(cal, in_process)
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    assert 4 < len(a["points"]) <= 8  # the design, then Nelder–Mead within the budget
    # Log scale: every duration_scale lies in the range, and the design spreads over it.
    scales = [p["values"]["model.duration_scale"] for p in a["points"]]
    assert all(0.5 <= s <= 2.0 for s in scales)
    assert min(scales) < 0.8 and max(scales) > 1.25


def test_gap_and_met_by_hand() -> None:
    assert cb.gap(25.0, (-math.inf, 30.0)) == 0.0
    assert cb.gap(36.0, (-math.inf, 30.0)) == pytest.approx(6 / 30)
    assert cb.gap(51.0, (60.0, 85.0)) == pytest.approx(9 / 85)
    assert cb.gap(90.0, (60.0, 85.0)) == pytest.approx(5 / 85)
    assert cb.gap(None, (60.0, 85.0)) == math.inf
    assert cb.met([61.0, 84.0], 70.0, (60.0, 85.0))
    assert not cb.met([59.0, 84.0], 70.0, (60.0, 85.0))
    assert cb.met([None, None], 70.0, (60.0, 85.0))  # one run: its mean


def _point(index: int, gaps: dict[str, float], met: dict[str, bool], priority=("a",)) -> dict:
    targets = {t: {"gap": g, "met": met[t], "mean": g, "ci": [None, None]} for t, g in gaps.items()}
    return {
        "index": index,
        "targets": targets,
        "loss": sum(g * g for g in gaps.values()),
        "objective": sum(g * g * (100 if t in priority else 1) for t, g in gaps.items()),
        "meets_all": all(met.values()),
        "meets_priority": all(met[t] for t in priority),
    }


def test_pareto_front_and_the_choice_by_hand() -> None:
    points = [
        _point(0, {"a": 0.0, "b": 0.5}, {"a": True, "b": False}),
        _point(1, {"a": 0.1, "b": 0.1}, {"a": False, "b": False}),  # the compromise
        _point(2, {"a": 0.0, "b": 0.6}, {"a": True, "b": False}),  # dominated by 0
        _point(3, {"a": 0.4, "b": 0.0}, {"a": False, "b": True}),
        _point(4, {"a": 0.2, "b": 0.2}, {"a": False, "b": False}),  # dominated by 1
    ]
    assert cb.pareto(points, ["a", "b"]) == [0, 1, 3]
    # No point meets both: not the compromise (lowest loss, meets none), but the lowest loss of
    # those that meet the priority target.
    chosen, reason = cb.choose(points)
    assert chosen["index"] == 0 and "priority" in reason
    both = [*points, _point(5, {"a": 0.0, "b": 0.0}, {"a": True, "b": True})]
    assert cb.choose(both)[0]["index"] == 5
    none = [points[1], points[3], points[4]]
    assert cb.choose(none)[0]["index"] == 1  # lowest objective (priority-weighted)


@pytest.mark.slow
def test_the_cli_writes_every_output_and_resumes_without_rerunning(tmp_path: Path, capsys) -> None:
    path = _file(
        tmp_path,
        SHORT
        + """
[parameters."model.drift_per"]
low = "0.3s"
high = "0.8s"
[parameters."model.track_hold"]
low = "0s"
high = "4s"
[targets]
claims = ["fig8a_naive", "fig8b_learnt"]
bands = { fig8a_naive = "< 45", fig8b_learnt = "60-85" }
priority = ["fig8b_learnt"]
[validation]
seeds = 3
[search]
seeds = 2
initial = 4
budget = 7
""",
    )
    out = tmp_path / "out"
    args = ["calibrate", str(path), "--out", str(out), "--workers", "2", "--quiet"]
    assert main(args) == 0
    names = {p.name for p in out.iterdir()}
    assert names == {"evaluations.jsonl", *PRODUCTS}
    found = json.loads((out / "calibration.json").read_text())
    assert len(found["points"]) <= 7 and found["validation_seeds"] == [1000, 1001, 1002]
    roles = {r["id"]: r["role"] for r in found["validation"]}
    assert roles["fig8a_naive"] == roles["fig8b_learnt"] == "target"
    assert roles["fig7_dyna_policy"] == "held out"
    # The calibrated scenario is the base plus the fitted values, and loads.
    calibrated = load_scenario(out / "calibrated.toml")
    values = found["best"]["values"]
    expected = load_scenario(
        LOCKDOWN,
        {
            "duration": "3h",
            "metrics.window": "1h",
            "model.drift_per": f"{int(values['model.drift_per'])}ms",
            "model.track_hold": f"{int(values['model.track_hold'])}ms",
        },
    )
    assert calibrated.model == expected.model and calibrated.duration_ms == expected.duration_ms
    for png in ("loss.png", "pareto.png"):
        import matplotlib.image as mpimg

        pixels = mpimg.imread(out / png)
        assert pixels.std() > 0.05  # not blank
    runs = (out / "evaluations.jsonl").read_text().splitlines()
    assert len(runs) == len(found["points"]) * 2 + 2 * 3
    # Again: every run is in the file, nothing runs twice, the same result, and it says so.
    capsys.readouterr()
    assert main(args) == 0
    assert f"(0 runs made now, {len(runs)} from evaluations.jsonl)" in capsys.readouterr().out
    assert (out / "evaluations.jsonl").read_text().splitlines() == runs
    again = json.loads((out / "calibration.json").read_text())
    assert again["points"] == found["points"] and again["best"] == found["best"]


@pytest.mark.parametrize(
    ("body", "message"),
    [
        (
            DRIFT + '[targets]\nclaims = ["fig9"]\n',
            r"targets\.claims\[0\]: unknown claim 'fig9'",
        ),
        (
            '[parameters."model.track_hold"]\nlow = "-1s"\nhigh = "1s"\n' + NAIVE,
            r'parameters\."model\.track_hold"\.low',
        ),
        (
            '[parameters."model.drift_per"]\nlow = "1s"\nhigh = "0.2s"\n' + NAIVE,
            r"expected low < high",
        ),
        (
            '[parameters."model.no_such_key"]\nlow = 1\nhigh = 2\n' + NAIVE,
            r'parameters\."model\.no_such_key"\.low: the scenario rejects this value',
        ),
        (
            DRIFT + NAIVE + '[validation]\nclaims = ["fig8a_naive"]\n',
            r"is a target: a claim the search fitted cannot validate it",
        ),
        (
            DRIFT + NAIVE + "[validation]\nfirst_seed = 3\n[search]\nseeds = 5\n",
            r"validation\.first_seed: the validation seeds 3\.\.22 overlap the search seeds 0\.\.4",
        ),
        (
            DRIFT + NAIVE + 'bands = { fig8a_naive = "about 30" }\n',
            r"targets\.bands\.fig8a_naive: expected a band",
        ),
        (
            DRIFT + NAIVE + '[search]\nmethod = "cma"\n',
            r"search\.method: expected one of 'nelder-mead', 'tpe', found 'cma'",
        ),
        (
            DRIFT + NAIVE + '[search]\nmethod = "tpe"\nbatch = 0\n',
            r"search\.batch: expected an integer from 1 to 256",
        ),
        (
            DRIFT + NAIVE + "[search]\ndesign_seed = 4294967296\n",
            r"search\.design_seed: expected an integer from 0 to 4,294,967,295, found 4294967296",
        ),
        (
            DRIFT + NAIVE + "[search]\nfirst_seed = 9223372036854775807\n",
            r"search\.first_seed: expected an integer from 0 to 9,223,372,036,854,774,807",
        ),
        (
            DRIFT + NAIVE + "[validation]\nfirst_seed = -1\n",
            r"validation\.first_seed: expected an integer from 0 to",
        ),
    ],
)
def test_a_bad_calibration_file_is_refused_with_its_key(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], body: str, message: str
) -> None:
    path = _file(tmp_path, body)
    with pytest.raises(CalibrationError, match=message):
        load_calibration(path)
    out = tmp_path / "out"
    assert main(["calibrate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and "Traceback" not in err
    assert not out.exists()


def test_an_unrelated_file_in_the_output_folder_is_never_replaced(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = _file(
        tmp_path,
        '[parameters."model.drift_per"]\nlow = "0.2s"\nhigh = "1s"\n'
        '[targets]\nclaims = ["fig8a_naive"]\n',
    )
    out = tmp_path / "notes"
    out.mkdir()
    (out / "report.md").write_text("my notes")
    assert main(["calibrate", str(path), "--out", str(out)]) == 2
    assert "refusing to replace it" in capsys.readouterr().err
    assert (out / "report.md").read_text() == "my notes"
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]


def test_parse_reports_every_problem_at_once(tmp_path: Path) -> None:
    text = (
        f'scenario = "{LOCKDOWN}"\nbogus = 1\n[parameters."model.drift_per"]\nlow = "0.2s"\n'
        '[targets]\nclaims = ["fig8a_naive", "fig8a_naive"]\n[search]\nseeds = 0\n'
    )
    with pytest.raises(CalibrationError) as info:
        parse_calibration(text, tmp_path / "c.toml")
    message = str(info.value)
    for part in ("bogus", "missing high", "listed twice", "search.seeds"):
        assert part in message


def test_a_scenario_given_as_a_calibration_file_is_named_as_such(capsys) -> None:
    assert main(["calibrate", str(LOCKDOWN), "--out", "unused"]) == 2
    err = capsys.readouterr().err
    assert "this is a scenario file, not a calibration file" in err
    assert len(err.strip().splitlines()) == 1


#: Five of the open parameters at once (issue 29's wide search), on a short house.
WIDE = """
[parameters."model.drift_per"]
low = "0.2s"
high = "1s"
[parameters."model.track_hold"]
low = "0s"
high = "5s"
[parameters."model.failure_time"]
low = "0.5s"
high = "60s"
log = true
[parameters."model.stimulus_scale"]
low = 50
high = 400
log = true
[parameters."learners.dyna_q_plus.exploration.dr"]
low = -0.02
high = -0.0005
[targets]
claims = ["fig8b_learnt", "fig8a_naive"]
bands = { fig8a_naive = "< 45", fig8b_learnt = "40-85" }
priority = ["fig8b_learnt"]
[validation]
seeds = 2
"""


class _Counting:
    """The in-process runner, counting the runs it is given (a rerun must be given none)."""

    def __init__(self, cache: dict) -> None:
        self.cache, self.ran = cache, 0

    def __call__(self, tasks):
        out = []
        for t in tasks:
            if t.key not in self.cache:
                self.ran += 1
                self.cache[t.key] = t()
            out.append(self.cache[t.key])
        return out


@pytest.mark.slow
def test_tpe_searches_five_parameters_deterministically_and_a_rerun_runs_nothing(tmp_path):
    """TPE after the design: it spends the budget in batches, inside the box, the same points
    for the same file; replayed on the runs already made (what a resumed calibration does with
    evaluations.jsonl), it asks the same points and runs nothing."""
    path = _file(
        tmp_path,
        SHORT + WIDE + '[search]\nmethod = "tpe"\nseeds = 2\ninitial = 4\nbudget = 12\nbatch = 4\n',
    )
    cal = load_calibration(path)
    assert (cal.method, cal.batch) == ("tpe", 4)
    first = _Counting({})
    a = cb.calibrate(cal, first)
    assert [p["stage"] for p in a["points"]] == ["design"] * 4 + ["tpe"] * 8
    assert a["refinement"] == {
        "ran": True,
        "method": "tpe",
        "rounds": 2,
        "batch": 4,
        "message": "budget spent",
    }
    assert first.ran == 12 * 2
    for p in a["points"]:
        for q in cal.parameters:
            assert q.low <= p["values"][q.key] <= q.high, (q.key, p["values"])
    again = _Counting(first.cache)
    b = cb.calibrate(cal, again)
    assert again.ran == 0
    assert json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)
    # The frontier: one row per level of the priority target's band, each its best point.
    trade = a["frontier"]
    assert (trade["x"], trade["y"]) == ("fig8b_learnt", "fig8a_naive")
    assert [lv["x_from"] for lv in trade["levels"]] == [40, 49, 58, 67, 76]


def _scored(index: int, x: float, y: float, band_x=(60.0, 85.0), band_y=(-math.inf, 30.0)):
    targets = {}
    for name, mean, band in (("x", x, band_x), ("y", y, band_y)):
        g = cb.gap(mean, band)
        targets[name] = {"mean": mean, "ci": [mean - 1, mean + 1], "gap": g, "met": g == 0}
    return {"index": index, "values": {"k": float(index)}, "targets": targets}


def test_the_frontier_by_hand():
    """For each level of x's band, the point in it with the lowest y (y's band is "< 30");
    empty levels stay empty; the box is entered only where both means are in their bands."""
    bands = {"x": (60.0, 85.0), "y": (-math.inf, 30.0)}
    points = [
        _scored(0, 62, 50),
        _scored(1, 63, 41),  # the best of 60-65
        _scored(2, 71, 55),
        _scored(3, 84.9, 35),  # 80-85: its upper end belongs to the last level
        _scored(4, 85, 33),  # the band's end is in the last level too
        _scored(5, 40, 20),  # below the band: in no level
    ]
    trade = frontier(points, "x", "y", bands)
    best = [None if lv["best"] is None else lv["best"]["index"] for lv in trade["levels"]]
    assert best == [1, None, 2, None, 4]
    assert [lv["points"] for lv in trade["levels"]] == [2, 0, 1, 0, 2]
    assert trade["in_box"] == [] and trade["meets_both"] == []
    assert trade["closest"]["index"] == 4  # the smallest of the larger relative gaps: 3/30
    inside = [*points, _scored(6, 70, 25)]
    trade = frontier(inside, "x", "y", bands)
    assert trade["in_box"] == [6] and trade["meets_both"] == [6]
    assert trade["levels"][2]["best"]["index"] == 6
    assert frontier(points, "y", "x", {"x": bands["x"], "y": bands["y"]}) is None


def test_the_folder_holds_one_calibration_and_scenario_out_is_none_of_its_files(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """--scenario-out OUT/evaluations.jsonl replaced the resume cache with TOML; another
    calibration's folder had its results replaced. Both are refused before anything runs."""
    path = _file(
        tmp_path,
        '[parameters."model.drift_per"]\nlow = "0.2s"\nhigh = "1s"\n'
        '[targets]\nclaims = ["fig8a_naive"]\n',
    )
    out = tmp_path / "out"
    out.mkdir()
    rows = out / "evaluations.jsonl"
    rows.write_text('{"run": "r0", "status": "ok"}\n')
    for own in ("evaluations.jsonl", "calibration.json", "report.md"):
        args = ["calibrate", str(path), "--out", str(out), "--scenario-out", str(out / own)]
        assert main(args) == 2
        assert "one of the calibration's own files in --out" in capsys.readouterr().err
    assert rows.read_text() == '{"run": "r0", "status": "ok"}\n'
    new = tmp_path / "new"  # the --out folder itself, not made yet: refused before the run
    assert main(["calibrate", str(path), "--out", str(new), "--scenario-out", str(new)]) == 2
    assert "this is the --out folder" in capsys.readouterr().err and not new.exists()
    other = {"name": "another", "parameters": [], "targets": [], "points": [], "validation": []}
    (out / "calibration.json").write_text(json.dumps(other))
    assert main(["calibrate", str(path), "--out", str(out)]) == 2
    assert "holds calibration 'another'" in capsys.readouterr().err
    assert json.loads((out / "calibration.json").read_text()) == other
