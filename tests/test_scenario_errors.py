"""Scenario files' errors: every one names its file, key and what was expected, all are
reported together, and the checks stay quick and readable on files with thousands of entries."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scenario_helpers import PERSON, issues, parse

from minisim.scenario import ScenarioError, load_scenario, people
from minisim.units import DAY, MINUTE, SECOND

# --- errors -----------------------------------------------------------------------------------


ERRORS = [
    # (toml, key, part of the message)
    ('nmae = "x"', "nmae", 'did you mean "name"'),
    ('extnds = "x.toml"', "extnds", 'did you mean "extends"'),
    ("duration = 0", "duration", "> 0"),
    ('duration = "5"', "duration", "unit is missing"),
    ('start = "yesterday"', "start", "date-time"),
    ("start = 2020-09-14T08:00:00+02:00", "start", "time zone"),
    ("name = 3", "name", "non-empty string"),
    ('[model]\ntik = "1s"', "model.tik", 'did you mean "tick"'),
    ('[model]\ntick = "0.0001s"', "model.tick", "whole milliseconds"),
    ('[model]\ntick = "0s"', "model.tick", "> 0"),
    ("[model]\ntick = true", "model.tick", "expected a duration"),
    ('[model]\nintegrator = "exakt"', "model.integrator", '"exact" or "tick"'),
    ("[model]\nstimulus_scale = true", "model.stimulus_scale", "found true (a boolean)"),
    ("[model]\nstimulus_scale = 0", "model.stimulus_scale", "> 0"),
    ('[model]\nfailure_time = "0s"', "model.failure_time", "> 0"),
    ('[model]\nmusic_restart = "yes"', "model.music_restart", "true or false"),
    ("[model]\nmodel = nan", "model.model", "unknown key"),
    ("[model.drives.boredum]\ndrift = 1", "model.drives.boredum", 'did you mean "boredom"'),
    ('[model.drives.boredom]\ndrift = "fast"', "model.drives.boredom.drift", "number"),
    ("[model.drives.social]\ninitial = 120", "model.drives.social.initial", "[0, 100]"),
    ("[model.drives.social]\nrange = [0, 50]", "model.drives.social.range", "default initial"),
    ("[model.drives.boredom]\nideal = -1", "model.drives.boredom.ideal", "range"),
    ("[model.drives.boredom]\nrange = [50, 10]", "model.drives.boredom.range", "low < high"),
    ('[model.drives.boredom]\nrange = [0, "x"]', "model.drives.boredom.range[1]", "number"),
    (
        '[model.drives.boredom]\nstimuli = ["user", "musik"]',
        "model.drives.boredom.stimuli[1]",
        'did you mean "music"',
    ),
    ("[model.stimuli.user]\ngain = -2", "model.stimuli.user.gain", ">= 0"),
    ("[model.stimuli.smell]\ngain = 2", "model.stimuli.smell", "unknown stimulus"),
    ("[model.behaviours.fly]", "model.behaviours.fly", "unknown behaviour"),
    (
        "[model.behaviours.dance]\neffects = { bordom = 1 }",
        "model.behaviours.dance.effects.bordom",
        "unknown drive",
    ),
    (
        "[model.behaviours.dance]\neffects = { boredom = false }",
        "model.behaviours.dance.effects.boredom",
        "number",
    ),
    ('[model.behaviours.dance]\nneeds = ["dj"]', "model.behaviours.dance.needs[0]", "stimulus"),
    (
        '[model.behaviours.dance]\nduration = { dist = "uniform", low = "60s", high = "20s" }',
        "model.behaviours.dance.duration.low",
        "low <= high",
    ),
    (
        '[model.behaviours.dance]\nduration = { dist = "uniform", low = "1s", high = "0s" }',
        "model.behaviours.dance.duration.high",
        "> 0",
    ),
    (
        '[model.behaviours.dance]\nduration = { dist = "gauss", mean = "1s" }',
        "model.behaviours.dance.duration.dist",
        '"uniform"',
    ),
    (
        '[model.behaviours.dance]\nduration = { low = "1s" }',
        "model.behaviours.dance.duration",
        "missing dist",
    ),
    (
        '[model.behaviours.sleep]\nduration = { dist = "lognormal", median = "9s" }',
        "model.behaviours.sleep.duration",
        "missing sigma",
    ),
    (
        '[model.behaviours.sleep]\nduration = { dist = "fixed", value = "9s", mean = "1s" }',
        "model.behaviours.sleep.duration.mean",
        "unknown key",
    ),
    ('[model.behaviours.sleep]\nduration = "0s"', "model.behaviours.sleep.duration", "> 0"),
    ('[learning]\nmode = "twin"', "learning.mode", 'did you mean "twins"'),
    ('[learning]\nacting = "dyna"', "learning.acting", "expected"),
    ('[learning]\nlearners = ["q_learning"]', "learning.acting", "the default"),
    (
        '[learning]\nacting = "q_lambda"\nlearners = ["q_learning"]',
        "learning.acting",
        "learners that run",
    ),
    ('[learning]\nlearners = ["sarsa"]', "learning.learners[0]", "learner"),
    ('[learning]\nlearners = ["q_lambda", "q_lambda"]', "learning.learners[1]", "twice"),
    ("[learning]\nlearners = []", "learning.learners", "at least one"),
    ("[learners.q_learning]\nlam = 0.5", "learners.q_learning.lam", "q_lambda"),
    ("[learners.q_lambda]\nkappa = 0", "learners.q_lambda.kappa", "dyna_q_plus"),
    ('[learners.q_learning]\nkind = "q_lambda"', "learners.q_learning.kind", "always of kind"),
    ("[learners.mine]\nkappa = 0", "learners.mine.kind", "needs kind"),
    ('[learners.mine]\nkind = "sarsa"', "learners.mine.kind", '"q_learning"'),
    ('[learners.mine]\nkind = "random"\ngamma = 0.5', "learners.mine.gamma", "only kind"),
    ("[learners.q_learning]\ngamma = 1", "learners.q_learning.gamma", "[0, 1)"),
    ("[learners.q_learning]\nalpha = 0", "learners.q_learning.alpha", '"1/n"'),
    ('[learners.q_learning]\nalpha = "1/N"', "learners.q_learning.alpha", '"1/n"'),
    (
        "[learners.dyna_q_plus]\nplanning_steps = 2.5",
        "learners.dyna_q_plus.planning_steps",
        "whole number",
    ),
    ("[learners.dyna_q_plus]\nmin_samples = 0", "learners.dyna_q_plus.min_samples", ">= 1"),
    ("[learners.dyna_q_plus]\nkappa = -1", "learners.dyna_q_plus.kappa", ">= 0"),
    (
        '[learners.dyna_q_plus]\nplanning_choice = "boltzman"',
        "learners.dyna_q_plus.planning_choice",
        'did you mean "boltzmann"',
    ),
    (
        "[learners.dyna_q_plus]\nplanning_choice = true",
        "learners.dyna_q_plus.planning_choice",
        '"uniform" or "boltzmann"',
    ),
    (
        '[learners.q_lambda]\nplanning_choice = "boltzmann"',
        "learners.q_lambda.planning_choice",
        'applies to learners of kind "dyna_q_plus" only, not to q_lambda',
    ),
    (
        '[learners.mine]\nkind = "q_learning"\nplanning_choice = "uniform"',
        "learners.mine.planning_choice",
        'applies to learners of kind "dyna_q_plus" only, not to q_learning',
    ),
    (
        '[learners.q_learning]\nexploration = { kind = "epsilon_greedy", epsilon = 2 }',
        "learners.q_learning.exploration.epsilon",
        "[0, 1]",
    ),
    (
        '[learners.q_learning]\nexploration = { kind = "epsilon_greedy", t0 = 2 }',
        "learners.q_learning.exploration.t0",
        "boltzmann",
    ),
    (
        "[learners.q_learning]\nexploration = { dr = 0.1 }",
        "learners.q_learning.exploration.dr",
        "<= 0",
    ),
    ('person = "Ana"', "person", "[[person]]"),
    ('[[person]]\nvisits = ["08:00-09:00"]', "person[0].name", "needs a non-empty name"),
    ('[[person]]\nname = ""\nvisits = ["08:00-09:00"]', "person[0].name", "non-empty"),
    (PERSON + PERSON, "person[1].name", "already used by person[0]"),
    ('[[person]]\nname = "A"', "person[0]", "visits"),
    (
        '[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\n'
        'arrivals = [{ between = "09:00-10:00", per_hour = 1 }]',
        "person[0]",
        "never both",
    ),
    ('[[person]]\nname = "A"\nvisits = []', "person[0].visits", "non-empty"),
    ('[[person]]\nname = "A"\nvisits = ["08:00-08:00"]', "person[0].visits[0]", "zero length"),
    ('[[person]]\nname = "A"\nvisits = ["08:00-24:00"]', "person[0].visits[0]", "00:00"),
    (
        PERSON + '[[person]]\nname = "B"\nvisits = ["07:00-08:00", "07:30-09:00"]',
        "person[1].visits[1]",
        'overlaps visits[0] ("07:00-08:00")',
    ),
    (
        '[[person]]\nname = "A"\nvisits = ["07:00-08:00", "23:00-07:30"]',
        "person[0].visits[1]",
        "modulo 24 h",
    ),
    (
        '[[person]]\nname = "A"\nvisits = ["22:00-02:00", "01:00-03:00"]',
        "person[0].visits[1]",
        "overlap",
    ),
    ('[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\njitter = -1', "person[0].jitter", ""),
    (
        '[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\nstay = "1h"',
        "person[0].stay",
        "Poisson",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-10:00", per_hour = 1 }]\n'
        'jitter = "1m"',
        "person[0].jitter",
        "scripted",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-10:00", per_hour = -1 }]',
        "person[0].arrivals[0].per_hour",
        "in [0, 3600]",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-12:00", per_hour = 1 }, '
        '{ between = "11:00-13:00", per_hour = 1 }]',
        "person[0].arrivals[1].between",
        'overlaps arrivals[0] ("09:00-12:00")',
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ per_hour = 1 }]',
        "person[0].arrivals[0]",
        "missing between",
    ),
    (
        '[[person]]\nname = "A"\narrivals = [{ between = "09:00-10:00", per_hour = 1 }]\n'
        'stay = { dist = "exponential", mean = 0 }',
        "person[0].stay.mean",
        "> 0",
    ),
    ("[perception.user]\nmiss_rate = 1", "perception.user.miss_rate", "[0, 1)"),
    ("[perception.music]\nfalse_rate = -0.1", "perception.music.false_rate", "[0, 1)"),
    ('[perception.user]\nmiss_length = "0s"', "perception.user.miss_length", "> 0"),
    ("[perception.camera]", "perception.camera", "unknown sensor"),
    ('duration = "1h"\n[metrics]\nwindow = "2h"', "metrics.window", "no longer than the duration"),
    ('[metrics]\nsample_every = "0s"', "metrics.sample_every", "> 0"),
]


@pytest.mark.parametrize(("text", "key", "expected"), ERRORS, ids=[e[1] for e in ERRORS])
def test_validation_error_names_file_key_and_expectation(
    text: str, key: str, expected: str
) -> None:
    found = issues(text)
    assert key in found, found
    assert expected in found[key]
    assert str(ScenarioError("test.toml", key, found[key])).startswith(f"test.toml: {key}: ")


def test_all_errors_are_reported_together() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse('duration = -1\n[model]\ntick = "x"\n[perception.user]\nmiss_rate = 2\n')
    err = caught.value
    assert [i.key for i in err.issues] == ["duration", "model.tick", "perception.user.miss_rate"]
    assert (err.source, err.key) == ("test.toml", "duration")
    lines = str(err).splitlines()
    assert len(lines) == 3 and all(line.startswith("test.toml: ") for line in lines)
    assert lines[1].startswith("test.toml: model.tick: expected a duration")


def test_error_pickles() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse("duration = true\n[model]\ntick = 0")
    copy = pickle.loads(pickle.dumps(caught.value))
    assert copy.issues == caught.value.issues and str(copy) == str(caught.value)


def test_toml_syntax_error_has_line_and_column() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse('name = "x"\n[model]\ntick = = 1\n')
    err = caught.value
    assert (err.line, err.key) == (3, "")
    assert str(err).startswith("test.toml:3:") and "invalid TOML" in str(err)


def test_missing_file_is_a_scenario_error(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "nope.toml")


# --- checks that scale (issue 14 item 11) ------------------------------------------------------


def _clock(ms: int) -> str:
    s = (ms // SECOND) % (DAY // SECOND)
    return f"{s // 3600:02d}:{s // 60 % 60:02d}:{s % 60:02d}"


def test_eight_thousand_visits_are_checked_quickly_and_an_overlap_is_still_found() -> None:
    import time

    spans = [(i * 10 * SECOND, i * 10 * SECOND + 5 * SECOND) for i in range(8000)]
    visits = [f"{_clock(a)}-{_clock(b)}" for a, b in spans]
    head = '[[person]]\nname = "A"\nvisits = ['
    text = head + ", ".join(f'"{v}"' for v in visits) + "]\n"
    began = time.perf_counter()
    loaded = parse(text)
    assert time.perf_counter() - began < 5  # a regression guard (was 18.7 s), not a benchmark
    assert len(loaded.people[0].schedule.visits) == 8000
    clash = f"{_clock(spans[4321][0] + 2 * SECOND)}-{_clock(spans[4321][1] + 2 * SECOND)}"
    began = time.perf_counter()
    found = issues(head + ", ".join(f'"{v}"' for v in [*visits, clash]) + "]\n")
    assert time.perf_counter() - began < 5
    assert found == {
        "person[0].visits[8000]": (
            f'expected visits that do not overlap (modulo 24 h), found "{clash}", '
            f'which overlaps visits[4321] ("{visits[4321]}")'
        )
    }


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 47), st.integers(1, 47)), min_size=1, max_size=12))
def test_the_overlap_check_reports_what_the_pairwise_check_did(slots) -> None:
    # The earlier all-pairs rule: an entry overlapping a kept one is reported against the
    # first such, and not kept.
    spans = [(a * 30 * MINUTE, a * 30 * MINUTE + n * 30 * MINUTE) for a, n in slots]
    texts = [f"{_clock(a)[:5]}-{_clock(b)[:5]}" for a, b in spans]
    expected: dict[str, str] = {}
    kept: list[int] = []
    for j, span in enumerate(spans):
        clash = next((k for k in kept if people._overlaps(span, spans[k])), None)
        if clash is None:
            kept.append(j)
        else:
            expected[f"person[0].visits[{j}]"] = (
                f'expected visits that do not overlap (modulo 24 h), found "{texts[j]}", '
                f'which overlaps visits[{clash}] ("{texts[clash]}")'
            )
    text = '[[person]]\nname = "A"\nvisits = [' + ", ".join(f'"{v}"' for v in texts) + "]\n"
    if expected:
        assert issues(text) == expected
    else:
        assert len(parse(text).people[0].schedule.visits) == len(spans)


def test_a_file_with_hundreds_of_problems_prints_the_first_twenty_and_a_count() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse("\n".join(f"bad{i} = 1" for i in range(500)))
    error = caught.value
    assert len(error.issues) == 500
    lines = str(error).splitlines()
    assert lines[:20] == [str(issue) for issue in error.issues[:20]]
    assert lines[20:] == ["… and 480 more problems"]
    assert lines[0].startswith('test.toml: bad0: unknown key "bad0"')
    # Twenty or fewer: every one, as before.
    with pytest.raises(ScenarioError) as caught:
        parse("\n".join(f"bad{i} = 1" for i in range(20)))
    assert len(str(caught.value).splitlines()) == 20 and "more problem" not in str(caught.value)


def test_messages_name_a_person_by_name_and_hint_at_the_fix() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse(
            '[[person]]\nname = "Ana"\nvisits = ["08:00-09:00"]\njitter = "15"\n'
            '[[person]]\nname = "Luis"\nvisits = ["08:00-09:00", "08:30-10:00"]\n'
            "[perception.user]\nmiss_rate = 8\n"
        )
    text = str(caught.value)
    assert 'person "Ana": jitter:' in text and '"15s"?' in text
    assert 'person "Luis": visits[1]: ' in text and 'overlaps visits[0] ("08:00-09:00")' in text
    assert "found 8 (a fraction: did you mean 0.08?)" in text
    # the keys stay the paths, for callers that match on them
    assert {i.key for i in caught.value.issues} >= {"person[0].jitter", "person[1].visits[1]"}
