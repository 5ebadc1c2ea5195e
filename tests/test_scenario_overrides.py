"""``--set KEY=VALUE``: read as a sweep's ``[set]`` values are, and named in its errors."""

from __future__ import annotations

import datetime as dt
import tomllib
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from minisim.scenario import ScenarioError, format_set, load_scenario, parse_set
from minisim.units import DAY

HOUSE = Path(__file__).resolve().parent.parent / "scenarios" / "lockdown-house.toml"


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("perception.user.miss_rate=0.2", ("perception.user.miss_rate", 0.2)),
        ("learners.dyna_q_plus.planning_steps=20", ("learners.dyna_q_plus.planning_steps", 20)),
        ("model.music_restart=false", ("model.music_restart", False)),
        ('duration="1d"', ("duration", "1d")),
        ("duration='1d'", ("duration", "1d")),
        ("model.effects=replace", ("model.effects", "replace")),  # a bare word is a string
        ("duration=1h", ("duration", "1h")),
        ("duration=1h 30 min", ("duration", "1h 30 min")),
        ("start=2020-09-14T08:00", ("start", "2020-09-14T08:00")),
        ("start=2020-09-14T08:00:00", ("start", dt.datetime(2020, 9, 14, 8))),
        ('person[0].visits=["08:00-09:00"]', ("person[0].visits", ["08:00-09:00"])),
        (
            'model.behaviours.dance.duration={ dist = "fixed", value = "1s" }',
            ("model.behaviours.dance.duration", {"dist": "fixed", "value": "1s"}),
        ),
        ("name=a=b", ("name", "a=b")),  # split at the first "="
        (" learning.mode = twins ", ("learning.mode", "twins")),
        ('description=""', ("description", "")),
    ],
)
def test_parse_set(text: str, expected: tuple[str, object]) -> None:
    assert parse_set(text) == expected


def test_values_parse_as_in_a_sweeps_set_table() -> None:
    # The same TOML value syntax: what a sweep file's [set] gives for the same spelling.
    for value in ("0.2", "20", "true", '"1d"', '["a", "b"]', "{ a = 1 }", "1_000", "-3"):
        assert parse_set(f"x={value}")[1] == tomllib.loads(f"[set]\nx = {value}")["set"]["x"]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("model.effects", "expected KEY=VALUE"),
        ("=replace", "expected KEY=VALUE"),
        ("model.effects=", 'expected a value after "="'),
        ("model..effects=add", "dotted key path"),
        ("person[x].jitter=1m", "dotted key path"),
        ('description="unclosed', "expected a TOML value"),
        ("person[0].visits=[1, 2", "expected a TOML value"),
        ("x={ a = 1", "expected a TOML value"),
        ("x=1\ny = 2", "expected"),
    ],
)
def test_a_malformed_option_names_itself(text: str, expected: str) -> None:
    with pytest.raises(ScenarioError) as caught:
        parse_set(text)
    assert str(caught.value).startswith(f"--set {text}: ")
    assert expected in caught.value.message


def test_option_errors_name_the_option_in_the_cli_wording() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse_set("model.effects")
    assert str(caught.value).startswith("--set model.effects: expected KEY=VALUE")


toml_values = st.recursive(
    st.one_of(
        st.booleans(),
        st.integers(-(10**6), 10**6),
        st.floats(allow_nan=False),
        st.text(max_size=12),
    ),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3),
        st.dictionaries(st.text(min_size=1, max_size=5), inner, max_size=3),
    ),
    max_leaves=6,
)


@given(toml_values)
def test_format_set_reads_back(value: object) -> None:
    assert parse_set(format_set("a.b[0]", value)) == ("a.b[0]", value)


def test_default_note_is_unchanged() -> None:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(HOUSE, {"perception.user.miss_rate": 2})
    (issue,) = caught.value.issues
    assert issue.message.endswith(" (from override perception.user.miss_rate = 2)")
    assert issue.override == "perception.user.miss_rate"
    assert issue.without_note().message == (
        "expected a number in [0, 1), found 2 (a fraction: did you mean 0.02?)"
    )


def test_origin_names_the_command_line_option() -> None:
    path, value = parse_set("perception.user.miss_rate=2")
    with pytest.raises(ScenarioError) as caught:
        load_scenario(HOUSE, {path: value, "duration": "1d"}, origin="--set")
    (issue,) = caught.value.issues
    assert str(issue) == (
        f"{HOUSE}: perception.user.miss_rate: expected a number in [0, 1), found 2 "
        "(a fraction: did you mean 0.02?) (from --set perception.user.miss_rate=2)"
    )


def test_origin_per_override_names_each_option() -> None:
    overrides = {"duration": "1x", "model.effects": "replce", "learning.mode": "twin"}
    origin = {"duration": "--duration 1x", "model.effects": "--set model.effects=replce"}
    with pytest.raises(ScenarioError) as caught:
        load_scenario(HOUSE, overrides, origin=origin)
    notes = {i.key: i.note for i in caught.value.issues}
    assert notes == {
        "duration": " (from --duration 1x)",
        "model.effects": " (from --set model.effects=replce)",
        "learning.mode": " (from override learning.mode = 'twin')",  # not in origin: default
    }


def test_an_override_that_cannot_be_set_names_its_origin() -> None:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(HOUSE, dict([parse_set("person[5].jitter=5m")]), origin="--set")
    (issue,) = caught.value.issues
    assert issue.key == "person[5].jitter" and "no [5]" in issue.message
    assert issue.message.endswith("(from --set person[5].jitter=5m)")


def test_parsed_options_run_as_overrides() -> None:
    overrides = dict(parse_set(t) for t in ("duration=1d", "model.effects=replace"))
    loaded = load_scenario(HOUSE, overrides, origin="--set")
    assert loaded.duration_ms == DAY and loaded.model.effects == "replace"


def test_a_quoted_segment_is_one_key_as_in_toml() -> None:
    """``learners."a b".kind`` names the learner ``a b`` (a dot inside quotes too), as the
    scenario file's ``[learners."a b"]`` does; a path with an empty or stray part is refused."""
    from minisim.scenario.overrides import path_tokens

    assert path_tokens('learners."a b".kind') == ["learners", "a b", "kind"]
    assert path_tokens('learners."v1.2".kind') == ["learners", "v1.2", "kind"]
    assert path_tokens("person[0].visits[1]") == ["person", 0, "visits", 1]
    for bad in ("a..b", "a.", ".a", '""', 'a"b', "a[x]"):
        with pytest.raises(ValueError, match="dotted key path"):
            path_tokens(bad)
    by_option = load_scenario(
        "scenarios/lockdown-house.toml",
        {
            'learners."a b".kind': "q_learning",
            "learning.learners": ["a b"],
            "learning.mode": "twins",
        },
    )
    assert [lid for lid, _ in by_option.learning.learners] == ["a b"]
