"""The study file: each bad key named with what was expected, the shipped studies' shape, a
folder of another study refused, the three household sets, the guide's keys, and files that are
no regular files refused unread."""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import LOCKDOWN
from study_helpers import tiny_text, write_study

from minisim.cli import main
from minisim.studies.robustness import report
from minisim.studies.robustness.file import StudyError, load_study, parse_study
from minisim.studies.robustness.households import Households
from minisim.studies.robustness.study import prepare

#: A test's oracles stay in its own folder (the user cache is tested on its own).
pytestmark = pytest.mark.usefixtures("no_user_cache")


STUDIES = Path(__file__).resolve().parent.parent / "studies"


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
