"""Counts without an upper bound (issue 28, class 4): every count a user gives (seeds,
households, points, restarts, workers, days) has a documented maximum, far above any use but
small enough to run. Past it: the option's argparse error or the file checker's located message,
exit status 2, no traceback and nothing written. The maximum itself is accepted, checked where
it is parsed (nothing that large is run)."""

from __future__ import annotations

import argparse
import hashlib
from pathlib import Path

import pytest
from conftest import LOCKDOWN, run_minisim

from minisim.cli import build_parser
from minisim.cli.common import (
    MAX_REPRODUCE_SEEDS,
    MAX_SEARCH_SEEDS,
    MAX_VALUE_SEEDS,
    MAX_WORKERS,
)
from minisim.studies.calibration import file as calibration_file
from minisim.studies.robustness import file as study_file
from minisim.studies.sweep import file as sweep_file

HUGE = "100000000000"  # the numbers of the issue: a typo, not a plan

# --------------------------------------------------------------------------------------------
# Options: (command words, option, low, high, dest)

EXECUTOR_COMMANDS = (
    ["reproduce", "sc.toml"],
    ["calibrate", "cal.toml"],
    ["study", "study.toml"],
    ["sweep", "sweep.toml"],
    ["evaluate", "sc.toml"],
    ["oracle", "sc.toml"],
)
OPTIONS = [
    (["reproduce", "sc.toml"], "--seeds", 1, MAX_REPRODUCE_SEEDS, "seeds"),
    (["evaluate", "sc.toml"], "--seeds", 1, MAX_VALUE_SEEDS, "seeds"),
    (["oracle", "sc.toml"], "--seeds", 1, MAX_SEARCH_SEEDS, "seeds"),
    (["oracle", "sc.toml"], "--fresh-seeds", 1, MAX_VALUE_SEEDS, "fresh_seeds"),
    (["oracle", "sc.toml"], "--random-starts", 0, 100, "random_starts"),
    (["schedule", "sc.toml"], "--days", 1, 366, "days"),
    *((words, "--workers", 1, MAX_WORKERS, "workers") for words in EXECUTOR_COMMANDS),
]
OPTION_IDS = [f"{words[0]} {option}" for words, option, *_ in OPTIONS]


def test_the_maxima_are_the_documented_ones():
    """The numbers docs/cli.md, scenarios/sweeps/README.md and the calibration README state."""
    assert (MAX_REPRODUCE_SEEDS, MAX_SEARCH_SEEDS, MAX_VALUE_SEEDS, MAX_WORKERS) == (
        1_000,
        1_000,
        100_000,
        512,
    )
    assert (sweep_file.MAX_SEEDS, sweep_file.MAX_RUNS) == (100_000, 200_000)
    assert (
        calibration_file.MAX_SEEDS,
        calibration_file.MAX_POINTS,
        calibration_file.MAX_RUNS,
    ) == (1_000, 10_000, 20_000)
    root = Path(__file__).resolve().parent.parent
    reference = (root / "docs" / "cli.md").read_text()
    for text in ("N from 1 to 1,000", "K from 1 to 100,000", "search households, 1 to 1,000"):
        assert text in reference
    assert "final value, 1 to 100,000" in reference
    assert reference.count("--dask local, 1 to 512") == len(EXECUTOR_COMMANDS)
    sweeps = (root / "scenarios" / "sweeps" / "README.md").read_text()
    assert "| `seeds` | integer from 1 to 100,000 |" in sweeps and "200,000 runs" in sweeps
    calibrations = (root / "scenarios" / "calibrations" / "README.md").read_text()
    for text in ("integers: 2 to 1,000", "from 1 to 10,000", "from `initial` to 10,000", "20,000"):
        assert text in calibrations


@pytest.mark.parametrize("words, option, low, high, dest", OPTIONS, ids=OPTION_IDS)
def test_an_option_at_its_bounds_is_accepted(words, option, low, high, dest):
    parser = build_parser()
    for value in (low, high):
        assert getattr(parser.parse_args([*words, option, str(value)]), dest) == value


@pytest.mark.parametrize("words, option, low, high, dest", OPTIONS, ids=OPTION_IDS)
def test_an_option_past_its_maximum_is_the_usage_error(capsys, words, option, low, high, dest):
    for text in (str(high + 1), HUGE, "9" * 5000):
        with pytest.raises(SystemExit) as stop:
            build_parser().parse_args([*words, option, text])
        assert stop.value.code == 2
        message = capsys.readouterr().err.strip().splitlines()[-1]
        expected = f"argument {option}: expected an integer from {low} to {high:,}, got "
        assert expected in message, message
        if len(text) <= 40:
            assert message.endswith(f"got '{text}'"), message
        else:  # shown cut short, never the whole 5000 digits (nor int()'s own error)
            assert message.endswith("... (5000 characters)") and len(message) < 200, message


def _subcommands() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    raise AssertionError("no subcommands")


def _integer_type(action: argparse.Action) -> bool:
    """Whether an option's type reads "1" or "0" as that integer (a count or a seed)."""
    for text in ("1", "0"):
        try:
            value = action.type(text)
        except (argparse.ArgumentTypeError, ValueError, TypeError):
            continue
        if isinstance(value, int) and value == int(text):
            return True
    return False


def test_every_integer_option_but_a_seed_has_a_maximum():
    """A count added later without a bound fails here: only a seed (any 64-bit number, by
    design) may take a trillion."""
    unbounded, counts = [], []
    for name, sub in _subcommands().items():
        for action in sub._actions:
            if not callable(action.type) or not _integer_type(action) or action.dest == "seed":
                continue
            counts.append((name, action.option_strings[0]))
            try:
                action.type("1000000000000")
            except argparse.ArgumentTypeError:
                continue
            unbounded.append(f"{name} {action.option_strings}")
    assert unbounded == []
    assert sorted(counts) == sorted((words[0], option) for words, option, *_ in OPTIONS)


# --------------------------------------------------------------------------------------------
# Sweep files


def _sweep(seeds: object, values: int = 1) -> str:
    grid = ", ".join(str(v / 100) for v in range(values))
    return (
        f'scenario = "{LOCKDOWN.as_posix()}"\nseeds = {seeds}\n'
        f'[grid]\n"perception.user.miss_rate" = [{grid}]\n'
    )


SWEEP_CASES = [
    # (the file, the message after "big.toml: seeds: ")
    (_sweep(sweep_file.MAX_SEEDS + 1), "expected an integer from 1 to 100,000, found 100001"),
    (_sweep(1000000000000), "expected an integer from 1 to 100,000, found 1000000000000"),
    (
        _sweep("1" + "0" * 60),
        "expected an integer from 1 to 100,000, found an integer of 61 digits",
    ),
    (_sweep(0), "expected an integer from 1 to 100,000, found 0"),
    (_sweep("true"), "expected an integer from 1 to 100,000, found true (a boolean)"),
    (
        _sweep(66_667, values=3),
        "expected at most 200,000 runs in all (cells x seeds), found 3 cells x 66,667 seeds = "
        "200,001 runs",
    ),
]


@pytest.mark.parametrize(
    "text, message", SWEEP_CASES, ids=["max+1", "trillion", "61 digits", "zero", "boolean", "runs"]
)
def test_a_sweep_count_past_its_maximum_is_located(text, message):
    with pytest.raises(sweep_file.SweepError) as err:
        sweep_file.parse_sweep(text, "big.toml")
    assert f"big.toml: seeds: {message}" in str(err.value), str(err.value)


@pytest.mark.slow  # spawns 100,000 seeds (about a second)
def test_a_sweep_at_its_maxima_is_accepted():
    sweep = sweep_file.parse_sweep(_sweep(sweep_file.MAX_SEEDS, values=2), "max.toml")
    assert sweep.seeds == len(sweep.run_seeds) == sweep_file.MAX_SEEDS
    assert len(sweep.cells) * sweep.seeds == sweep_file.MAX_RUNS


# --------------------------------------------------------------------------------------------
# Calibration files


def _calibration(search: str = "", validation: str = "", scenario: str = "") -> str:
    return (
        f'scenario = "{scenario or LOCKDOWN.as_posix()}"\n'
        '[parameters."model.drift_per"]\nlow = "0.2s"\nhigh = "1s"\n'
        '[targets]\nclaims = ["fig8a_naive"]\n'
        f"[validation]\nfirst_seed = 100000\n{validation}"
        f"[search]\n{search}"
    )


def test_a_calibration_at_its_maxima_is_accepted():
    most_seeds = calibration_file.parse_calibration(
        _calibration("seeds = 1000\ninitial = 16\nbudget = 20\n", "seeds = 1000\n"), "cal.toml"
    )
    assert len(most_seeds.seeds) == len(most_seeds.validation_seeds) == 1000
    most_points = calibration_file.parse_calibration(
        _calibration("seeds = 2\ninitial = 10000\nbudget = 10000\n"), "cal.toml"
    )
    assert most_points.initial == most_points.budget == calibration_file.MAX_POINTS
    assert most_points.budget * len(most_points.seeds) == calibration_file.MAX_RUNS


CALIBRATION_CASES = [
    # (search table, validation table, the located message)
    ("seeds = 1001\n", "", "search.seeds: expected an integer from 2 to 1,000, found 1001"),
    (f"seeds = {HUGE}\n", "", f"search.seeds: expected an integer from 2 to 1,000, found {HUGE}"),
    ("", "seeds = 1001\n", "validation.seeds: expected an integer from 2 to 1,000, found 1001"),
    (
        "",
        f"seeds = {HUGE}\n",
        f"validation.seeds: expected an integer from 2 to 1,000, found {HUGE}",
    ),
    (
        "seeds = 2\ninitial = 10001\nbudget = 10000\n",
        "",
        "search.initial: expected an integer from 1 to 10,000, found 10001",
    ),
    (
        "seeds = 2\nbudget = 10001\n",
        "",
        "search.budget: expected an integer from 1 to 10,000, found 10001",
    ),
    (
        f"budget = {HUGE}\n",
        "",
        f"search.budget: expected an integer from 1 to 10,000, found {HUGE}",
    ),
    (
        "seeds = 3\nbudget = 10000\n",
        "",
        "search.budget: expected at most 20,000 runs (budget x search.seeds), found 10,000 points "
        "x 3 seeds = 30,000 runs",
    ),
]
CALIBRATION_IDS = [
    "search seeds max+1",
    "search seeds huge",
    "validation seeds max+1",
    "validation seeds huge",
    "initial max+1",
    "budget max+1",
    "budget huge",
    "runs",
]


@pytest.mark.parametrize("search, validation, message", CALIBRATION_CASES, ids=CALIBRATION_IDS)
def test_a_calibration_count_past_its_maximum_is_located(search, validation, message):
    with pytest.raises(calibration_file.CalibrationError) as err:
        calibration_file.parse_calibration(_calibration(search, validation), "cal.toml")
    assert f"cal.toml: {message}" in str(err.value), str(err.value)


# --------------------------------------------------------------------------------------------
# Study files (their maxima were there before: checked here with the rest)


def _study(scenario: str = "", **counts: int | str) -> str:
    head = "".join(f"{k} = {v}\n" for k, v in counts.items())
    return (
        'learners = ["q_learning"]\nduration = "2h"\ncheckpoints = "1h"\n'
        + head
        + f'[[world]]\nname = "w"\nscenario = "{scenario or LOCKDOWN.as_posix()}"\n'
        + '[grid]\n"perception.user.miss_rate" = [0]\n'
    )


STUDY_COUNTS = [
    ("seeds", 1, study_file.MAX_SEEDS),
    ("households", 2, study_file.MAX_HOUSEHOLDS),
    ("search_households", 2, study_file.MAX_HOUSEHOLDS),
]


def test_a_study_at_its_maxima_is_accepted():
    study = study_file.parse_study(
        _study(**{key: high for key, _, high in STUDY_COUNTS}), "study.toml"
    )
    assert (study.seeds, study.households, study.search_households) == (1000, 1000, 1000)


@pytest.mark.parametrize("key, low, high", STUDY_COUNTS, ids=[k for k, _, _ in STUDY_COUNTS])
def test_a_study_count_past_its_maximum_is_located(key, low, high):
    for value in (high + 1, int(HUGE)):
        with pytest.raises(study_file.StudyError) as err:
            study_file.parse_study(_study(**{key: value}), "study.toml")
        message = f"study.toml: {key}: expected an integer from {low} to {high:,}, found {value}"
        assert message in str(err.value), str(err.value)


# --------------------------------------------------------------------------------------------
# The real command line: exit 2, the one message, no traceback, nothing written


def _tree(root: Path) -> dict[str, str]:
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


@pytest.fixture
def workspace(tmp_path):
    (tmp_path / "sc.toml").write_text(LOCKDOWN.read_text())
    files = {
        "big.toml": 'scenario = "sc.toml"\nseeds = 1000000000000\n',
        "runs.toml": 'scenario = "sc.toml"\nseeds = 100000\n[grid]\n'
        '"perception.user.miss_rate" = [0, 0.1, 0.2]\n',
        "search-seeds.toml": _calibration(f"seeds = {HUGE}\n", scenario="sc.toml"),
        "validation-seeds.toml": _calibration("", f"seeds = {HUGE}\n", scenario="sc.toml"),
        "initial.toml": _calibration(f"initial = {HUGE}\nbudget = 48\n", scenario="sc.toml"),
        "budget.toml": _calibration(f"budget = {HUGE}\n", scenario="sc.toml"),
        "cal-runs.toml": _calibration("seeds = 1000\nbudget = 10000\n", scenario="sc.toml"),
        "study-seeds.toml": _study("sc.toml", seeds=HUGE),
        "study-households.toml": _study("sc.toml", households=HUGE),
        "study-search.toml": _study("sc.toml", search_households=HUGE),
    }
    for name, text in files.items():
        (tmp_path / name).write_text(text)
    return tmp_path


def _option(words: list[str], option: str, high: int) -> tuple[list[str], str]:
    return (
        [*words, option, HUGE, "--out", "out"],
        f"argument {option}: expected an integer from {0 if 'random' in option else 1} to "
        f"{high:,}, got '{HUGE}'",
    )


CLI_CASES = [
    _option(["reproduce", "sc.toml"], "--seeds", MAX_REPRODUCE_SEEDS),
    _option(["evaluate", "sc.toml"], "--seeds", MAX_VALUE_SEEDS),
    _option(["oracle", "sc.toml"], "--seeds", MAX_SEARCH_SEEDS),
    _option(["oracle", "sc.toml"], "--fresh-seeds", MAX_VALUE_SEEDS),
    _option(["oracle", "sc.toml"], "--random-starts", 100),
    _option(["sweep", "big.toml"], "--workers", MAX_WORKERS),
    _option(["calibrate", "budget.toml"], "--workers", MAX_WORKERS),
    (
        ["schedule", "sc.toml", "--days", HUGE, "--plot", "out.png"],
        f"argument --days: expected an integer from 1 to 366, got '{HUGE}'",
    ),
    (
        ["sweep", "big.toml", "--out", "out"],
        "big.toml: seeds: expected an integer from 1 to 100,000, found 1000000000000",
    ),
    (
        ["sweep", "runs.toml", "--out", "out"],
        "runs.toml: seeds: expected at most 200,000 runs in all (cells x seeds), found 3 cells x "
        "100,000 seeds = 300,000 runs",
    ),
    *(
        (
            ["calibrate", f"{name}.toml", "--out", "out"],
            f"{name}.toml: {key}: expected an integer from {low} to {high}, found {HUGE}",
        )
        for name, key, low, high in (
            ("search-seeds", "search.seeds", 2, "1,000"),
            ("validation-seeds", "validation.seeds", 2, "1,000"),
            ("initial", "search.initial", 1, "10,000"),
            ("budget", "search.budget", 1, "10,000"),
        )
    ),
    (
        ["calibrate", "cal-runs.toml", "--out", "out"],
        "cal-runs.toml: search.budget: expected at most 20,000 runs (budget x search.seeds), "
        "found 10,000 points x 1,000 seeds = 10,000,000 runs",
    ),
    *(
        (
            ["study", f"{name}.toml", "--out", "out"],
            f"{name}.toml: {key}: expected an integer from {low} to 1,000, found {HUGE}",
        )
        for name, key, low in (
            ("study-seeds", "seeds", 1),
            ("study-households", "households", 2),
            ("study-search", "search_households", 2),
        )
    ),
]


@pytest.mark.slow
@pytest.mark.parametrize("args, message", CLI_CASES, ids=[" ".join(a[:3]) for a, _ in CLI_CASES])
def test_a_count_past_its_maximum_is_refused_by_the_command(workspace, args, message):
    before = _tree(workspace)
    p = run_minisim(*args, cwd=workspace)
    assert p.returncode == 2, (p.returncode, p.stderr)
    assert message in p.stderr, p.stderr
    assert "Traceback" not in p.stderr and "MemoryError" not in p.stderr, p.stderr
    assert p.stdout == ""
    assert _tree(workspace) == before
    assert not (workspace / "out").exists() and not (workspace / "out.png").exists()
