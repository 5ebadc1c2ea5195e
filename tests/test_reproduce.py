"""minisim reproduce: seeds in worker processes, claims aggregated from the runs' summaries."""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import time

import matplotlib.pyplot as plt
import pytest
from conftest import LOCKDOWN, run_minisim

from minisim.measure.metrics import mean_ci
from minisim.studies.reproduction.reproduce import READINGS, claims, closeness, verdicts


def test_mean_ci_matches_a_hand_calculation():
    mean, (low, high) = mean_ci([1.0, 2.0, 3.0])
    # sd = 1, t(0.975, 2) = 4.3027: half-width 4.3027 / sqrt(3).
    assert mean == 2.0
    assert high - mean == pytest.approx(4.302653 / math.sqrt(3), rel=1e-5)
    assert mean - low == pytest.approx(high - mean)
    assert mean_ci([5.0]) == (5.0, (None, None))
    assert mean_ci([None]) == (None, (None, None))


def _summary(steps, mse, agreement, wrong, first, last):
    learners = {
        lid: {
            "convergence_steps_mean": steps[lid],
            "mse_mean": mse[lid],
            "policy_agreement": agreement[lid],
            "wrong_states": wrong[lid],
        }
        for lid in steps
    }
    return {"learners": learners, "wellbeing": {"first_5h_mean": first, "last_5h_mean": last}}


def test_claims_hold_when_the_paper_figures_are_given():
    paper_like = _summary(
        steps={"dyna_q_plus": 46, "q_lambda": 68, "q_learning": 75},
        mse={"dyna_q_plus": 0.005, "q_lambda": 0.03, "q_learning": 0.02},
        agreement={"dyna_q_plus": 16, "q_lambda": 15, "q_learning": 15},
        wrong={
            "dyna_q_plus": [],
            "q_lambda": ["play|absent|off"],
            "q_learning": ["learn|absent|off"],
        },
        first=25.0,
        last=70.0,
    )
    table = claims([paper_like, paper_like], "default")
    assert all(r["holds"] for r in table), [r["claim"] for r in table if not r["holds"]]
    opposite = _summary(
        steps={"dyna_q_plus": 80, "q_lambda": 68, "q_learning": 60},
        mse={"dyna_q_plus": 0.05, "q_lambda": 0.01, "q_learning": 0.01},
        agreement={"dyna_q_plus": 9, "q_lambda": 8, "q_learning": 8},
        wrong={"dyna_q_plus": ["x"], "q_lambda": ["x"], "q_learning": ["x"]},
        first=50.0,
        last=30.0,
    )
    assert not any(r["holds"] for r in claims([opposite], "default"))


@pytest.mark.slow
def test_a_short_reproduce_writes_every_file_and_its_numbers_are_the_runs(tmp_path):
    out = tmp_path / "rep"
    p = run_minisim(
        "reproduce",
        LOCKDOWN,
        "--seeds",
        2,
        "--duration",
        "6h",
        "--out",
        out,
        "--readings",
        "default",
        "D-13 twins",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    table = json.loads((out / "claims.json").read_text())
    assert {r["reading"] for r in table} == {"default", "D-13 twins"}
    assert set(table[0]) == {"id", "claim", "reading", "paper", "ours_mean", "ours_ci", "holds"}
    runs = sorted((out / "runs" / "default").glob("seed*.summary.json"))
    assert [r.name for r in runs] == ["seed0.summary.json", "seed1.summary.json"]
    summaries = [json.loads(r.read_text()) for r in runs]
    dyna = next(r for r in table if r["reading"] == "default" and "fewest" in r["claim"])
    plain = [s["learners"]["dyna_q_plus"]["convergence_steps_mean"] for s in summaries]
    assert dyna["ours_mean"] == pytest.approx(sum(plain) / 2)
    late = next(r for r in table if r["reading"] == "default" and "once learnt" in r["claim"])
    assert late["ours_mean"] == pytest.approx(
        sum(s["wellbeing"]["last_5h_mean"] for s in summaries) / 2
    )
    twins = [json.loads(r.read_text()) for r in (out / "runs" / "D-13_twins").glob("*.json")]
    assert {s["mode"] for s in twins} == {"twins"}
    report = (out / "report.md").read_text()
    n_claims = len(table) // 2
    # The opening table: one row per claim under the default reading, its numbers the table's.
    opening = report.split("\n\n")[2].splitlines()
    assert len(opening) == 2 + n_claims
    first = [r for r in table if r["reading"] == "default"]
    for line, row in zip(opening[2:], first, strict=True):
        assert line.startswith(f"| {row['claim'].replace('|', chr(92) + '|')} |")
        mean = row["ours_mean"]
        assert (f"{mean:.3g}" if isinstance(mean, float) else str(mean)) in line
    # The readings matrix: one column per reading.
    assert "| claim | default | D-13 twins |" in report
    assert "learn\\|absent\\|off" in report
    # Every figure of every reading is a real, non-blank picture, linked from the report.
    for kind in ("fig5", "fig6", "fig7", "fig8", "learning"):
        for reading in ("default", "D-13_twins"):
            name = f"{kind}-{reading}.png"
            image = plt.imread(out / name)
            assert image.shape[0] > 200 and image.shape[1] > 400
            assert image[..., :3].std() > 0.05  # not one flat colour
            assert f"]({name})" in report


@pytest.mark.slow
def test_unknown_reading_is_a_usage_error(tmp_path):
    p = run_minisim("reproduce", LOCKDOWN, "--readings", "D-99", cwd=tmp_path)
    assert p.returncode == 2 and "D-99" in p.stderr and "Traceback" not in p.stderr
    assert set(READINGS) >= {"default", "D-4 replace", "D-9 dr=-0.0069", "D-13 twins"}


def _row(claim, reading, paper, mean, holds):
    return {"claim": claim, "reading": reading, "paper": paper, "ours_mean": mean, "holds": holds}


def test_closeness_is_the_relative_gap_to_the_papers_figure():
    assert closeness(_row("c", "r", 46, 46.0, True)) == 0.0
    assert closeness(_row("c", "r", 46, 23.0, False)) == pytest.approx(0.5)
    assert closeness(_row("c", "r", "< 0.01", 0.005, True)) == 0.0
    assert closeness(_row("c", "r", "< 0.01", 0.03, False)) == pytest.approx(2.0)
    assert closeness(_row("c", "r", "60-85", 70.0, True)) == 0.0
    assert closeness(_row("c", "r", "60-85", 28.0, False)) == pytest.approx(32 / 85)
    assert closeness(_row("c", "r", "60-85", None, None)) == math.inf


def test_verdicts_name_the_readings_that_reproduce_a_claim_or_come_nearer():
    table = [
        _row("wellbeing", "default", "60-85", 28.0, False),
        _row("wellbeing", "replace", "60-85", 99.0, False),
        _row("wellbeing", "twins", "60-85", 27.0, False),
        _row("steps", "default", 46, 47.0, True),
        _row("steps", "replace", 46, 37.0, True),
        _row("steps", "twins", 46, 70.0, False),
    ]
    wellbeing, steps = verdicts(table)
    assert wellbeing["row"]["reading"] == "default"
    assert wellbeing["holding"] == [] and wellbeing["closest"] == "replace"
    assert steps["holding"] == ["default", "replace"]
    assert steps["closest"] is None  # nothing is nearer 46 than the default's 47


# --------------------------------------------------------------------------------------------
# Reproduce on the shared executor: resumable, exactly once, the same claims on Dask

_PLAN = ("--seeds", 3, "--duration", "8h", "--readings", "default", "D-13 twins")


@pytest.fixture(scope="module")
def clean_reproduce(tmp_path_factory):
    out = tmp_path_factory.mktemp("clean") / "rep"
    p = run_minisim("reproduce", LOCKDOWN, *_PLAN, "--out", out, cwd=out.parent)
    assert p.returncode == 0, p.stderr
    return out


def _claims(out):
    return json.loads((out / "claims.json").read_text())


def _run_keys(out):
    return [json.loads(line)["run"] for line in (out / "runs.jsonl").read_text().splitlines()]


@pytest.mark.slow
def test_reproduce_prints_its_claims_table(clean_reproduce, tmp_path):
    p = run_minisim(
        "reproduce", LOCKDOWN, *_PLAN, "--out", clean_reproduce, "--resume", cwd=tmp_path
    )
    assert p.returncode == 0, p.stderr
    assert "Claims under the default reading" in p.stdout
    for row in _claims(clean_reproduce):
        if row["reading"] == "default":
            # each claim's row begins with its first words (a long claim wraps in its cell)
            assert " ".join(row["claim"].split()[:3]) in " ".join(p.stdout.split())
    assert "0 runs now, 6 already there" in p.stdout


def _cell_of(entry):
    low, high = entry["ci"]
    return f"{entry['mean']:.1f} [{low:.1f}, {high:.1f}]"


@pytest.mark.slow
def test_the_reports_policy_values_are_the_summaries_and_an_evaluations(clean_reproduce):
    from minisim.model.spaces import LEARNER_IDS, PAPER_POLICY
    from minisim.runner import policy_value as evaluate
    from minisim.scenario import load_scenario

    values = json.loads((clean_reproduce / "values.json").read_text())
    report = (clean_reproduce / "report.md").read_text()
    section = report.split("## What the learnt policies are worth")[1].split("\n## ")[0]
    header = next(line for line in section.splitlines() if line.startswith("| reading"))
    assert header == (
        "| reading | Fig. 7 | hand rule | Fig. 7, judged | "
        + " | ".join(f"{lid} greedy" for lid in LEARNER_IDS)
        + " |"
    )
    assert "minisim oracle" in section and "--oracle" in section
    for reading, folder in (("default", "default"), ("D-13 twins", "D-13_twins")):
        entry = values["readings"][reading]
        assert entry["seeds"] == [0, 1, 2] and entry["duration_seconds"] == 8 * 3600
        summaries = [
            json.loads((clean_reproduce / "runs" / folder / f"seed{s}.summary.json").read_text())
            for s in range(3)
        ]
        line = next(x for x in section.splitlines() if x.startswith(f"| `{reading}` |"))
        cells = [c.strip() for c in line.strip("|").split("|")]
        # Each learner's column: the mean over the seeds of its summaries' greedy_value.
        for k, lid in enumerate(LEARNER_IDS):
            greedy = [s["learners"][lid]["greedy_value"]["mean"] for s in summaries]
            ours = entry["learners"][lid]["greedy_value"]
            assert ours["mean"] == pytest.approx(sum(greedy) / 3)
            assert ours["ci"] == pytest.approx(list(mean_ci(greedy)[1]))
            assert cells[4 + k] == _cell_of(ours)
        assert cells[1] == _cell_of(entry["paper"]) and cells[2] == _cell_of(entry["hand_rule"])
    # Fig. 7's value, recomputed here with minisim.runner.policy_value on the runs' households and
    # duration.
    scenario = load_scenario(LOCKDOWN, {"duration": "8h"})
    table = evaluate.Table()
    evaluate.evaluate_into(table, scenario, [PAPER_POLICY], [0, 1, 2], evaluate.run_here)
    mine = table.series(PAPER_POLICY, [0, 1, 2])
    paper = values["readings"]["default"]["paper"]
    assert paper["per_seed"] == pytest.approx(mine)
    assert paper["mean"] == pytest.approx(sum(mine) / 3)
    assert paper["ci"] == pytest.approx(list(mean_ci(mine)[1]))
    # Judged as the runs judge their learners: the held-out households of seed 0.
    judged = evaluate.judge(scenario, 0, {"paper": PAPER_POLICY})["paper"]["greedy_value"]
    assert values["readings"]["default"]["paper_judged"]["per_seed"][0] == pytest.approx(
        judged["mean"]
    )


@pytest.mark.slow
def test_reproduce_stopped_then_resumed_has_every_run_exactly_once(clean_reproduce, tmp_path):
    out = tmp_path / "rep"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "minisim",
            "reproduce",
            str(LOCKDOWN),
            *map(str, _PLAN),
            "--workers",
            "1",
            "--out",
            str(out),
        ],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    runs = out / "runs.jsonl"
    deadline = time.monotonic() + 60
    while not (runs.exists() and runs.read_text().count("\n") >= 1):
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.02)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert "--resume" in stdout and not (out / "claims.json").exists()
    kept = _run_keys(out)
    assert 1 <= len(kept) < 6
    p = run_minisim("reproduce", LOCKDOWN, *_PLAN, "--out", out, cwd=tmp_path)
    assert p.returncode == 2 and "--resume" in p.stderr  # never silently appended to
    p = run_minisim("reproduce", LOCKDOWN, *_PLAN, "--out", out, "--resume", cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    keys = _run_keys(out)
    assert len(keys) == len(set(keys)) == 6 and keys[: len(kept)] == kept
    assert sorted(keys) == sorted(_run_keys(clean_reproduce))
    assert _claims(out) == _claims(clean_reproduce)


@pytest.mark.slow
def test_reproduce_on_dask_gives_the_same_claims_as_the_process_pool(clean_reproduce, tmp_path):
    out = tmp_path / "rep"
    p = run_minisim(
        "reproduce",
        LOCKDOWN,
        *_PLAN,
        "--dask",
        "local",
        "--workers",
        2,
        "--out",
        out,
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    assert _claims(out) == _claims(clean_reproduce)


@pytest.mark.slow
def test_a_changed_scenario_is_not_resumed_into_old_runs(clean_reproduce, tmp_path):
    p = run_minisim(
        "reproduce",
        LOCKDOWN,
        *_PLAN,
        "--set",
        "perception.user.miss_rate=0.2",
        "--out",
        clean_reproduce,
        "--resume",
        cwd=tmp_path,
    )
    assert p.returncode == 2 and "does not plan" in p.stderr, p.stderr


@pytest.mark.slow
def test_reproduce_with_oracle_values_it_and_each_learners_regret(tmp_path):
    out = tmp_path / "rep"
    p = run_minisim(
        "reproduce",
        LOCKDOWN,
        "--seeds",
        2,
        "--duration",
        "1h",
        "--readings",
        "default",
        "D-13 twins",
        "--oracle",
        "--set",
        "metrics.warmup=20m",
        "--out",
        out,
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    # default and D-13 twins share a world (only the protocol differs): one search for both
    assert sorted(x.name for x in out.glob("oracle-*.json")) == ["oracle-default.json"]
    found = json.loads((out / "oracle-default.json").read_text())
    values = json.loads((out / "values.json").read_text())["readings"]
    for reading in ("default", "D-13 twins"):
        entry = values[reading]
        assert entry["oracle"]["mean"] is not None and entry["oracle_judged"]["per_seed"]
        for row in entry["learners"].values():
            best, mine = entry["oracle_judged"]["per_seed"], row["greedy_value"]["per_seed"]
            diffs = [b - a for a, b in zip(mine, best, strict=True)]
            assert row["regret_vs_oracle_judged"]["mean"] == pytest.approx(sum(diffs) / 2)
    assert found["objective"] == "wellbeing" and len(found["policy"]) == 16
    report = (out / "report.md").read_text()
    assert "| oracle | oracle, judged |" in report and "Regret of each learner" in report


@pytest.mark.slow
def test_the_calibrated_reading_has_its_own_report_section(tmp_path):
    out = tmp_path / "rep"
    p = run_minisim(
        "reproduce",
        LOCKDOWN,
        "--seeds",
        2,
        "--duration",
        "6h",
        "--out",
        out,
        "--readings",
        "default",
        "calibrated",
        "perfect sensors",
        cwd=tmp_path,
    )
    assert p.returncode == 0, p.stderr
    report = (out / "report.md").read_text()
    section = report.split("## The calibrated reading", 1)[1].split("\n## ", 1)[0]
    assert "minisim calibrate scenarios/calibrations/lockdown-fig8.toml" in section
    assert "`fig8b_learnt` (priority)" in section
    table = json.loads((out / "claims.json").read_text())
    calibrated = {r["id"]: r for r in table if r["reading"] == "calibrated"}
    # Every claim is in the section's table, with the role the calibration gave it.
    for claim_id, row in calibrated.items():
        role = "target" if claim_id in ("fig8a_naive", "fig8b_learnt") else "held out"
        assert f"| {role} |" in section.split(row["claim"].replace("|", "\\|"), 1)[1].split("\n")[0]
    summary = json.loads((out / "runs" / "calibrated" / "seed0.summary.json").read_text())
    assert summary["overrides"] == {
        "duration": "6h",
        "model.drift_per": "528ms",
        "model.track_hold": "4497ms",
    }
    assert (out / "runs" / "perfect_sensors").is_dir()
