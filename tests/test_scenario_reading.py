"""Reading TOML at the loader: a byte-order mark is accepted, nesting too deep is one located
error (not a RecursionError traceback), for scenario and sweep files alike."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest

from minisim.scenario import ScenarioError, load_scenario, parse_scenario
from minisim.scenario.toml_text import MAX_DEPTH, read_toml
from minisim.studies.sweep.file import SweepError, load_sweep, parse_sweep

ROOT = Path(__file__).resolve().parent.parent
HOUSE = ROOT / "scenarios" / "lockdown-house.toml"


def test_a_byte_order_mark_is_skipped(tmp_path: Path) -> None:
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + HOUSE.read_bytes())
    assert load_scenario(path).people == load_scenario(HOUSE).people
    assert parse_scenario('\ufeffduration = "1d"\n', "x.toml").duration_ms == 86_400_000


def test_a_byte_order_mark_is_skipped_in_a_sweep_file(tmp_path: Path) -> None:
    path = tmp_path / "bom-sweep.toml"
    text = f'scenario = "{HOUSE}"\nseeds = 1\n[set]\nduration = "1h"\n'
    path.write_bytes(b"\xef\xbb\xbf" + text.encode())
    assert load_sweep(path).seeds == 1


def test_a_byte_order_mark_keeps_syntax_error_positions() -> None:
    with pytest.raises(ScenarioError) as caught:
        parse_scenario('\ufeffname = "x"\ntick = = 1\n', "x.toml")
    assert (caught.value.line, caught.value.column) == (2, 8)


DEEP = [
    ("x = " + "[" * 5000 + "]" * 5000, "invalid TOML"),  # the parser itself would recurse
    ("x = " + "{ a = " * 3000 + "1" + " }" * 3000, "invalid TOML"),
    ("x = " + "[" * 60 + "]" * 60, "x[0]"),  # parsed, but deeper than any key needs
    (".".join(["a"] * 3000) + " = 1", "a.a.a"),  # dotted keys nest tables too
]


@pytest.mark.parametrize(("text", "where"), DEEP, ids=["arrays", "tables", "60", "dotted"])
def test_deep_nesting_is_one_located_error(text: str, where: str) -> None:
    with pytest.raises(ScenarioError) as caught:
        parse_scenario('name = "deep"\n' + text + "\n", "deep.toml")
    err = caught.value
    assert len(err.issues) == 1 and err.source == "deep.toml"
    assert f"nested at most {MAX_DEPTH} deep" in err.message
    assert where in str(err)
    if where == "invalid TOML":  # located at the bracket where the nesting gets too deep
        opening = [i for i, c in enumerate(text) if c in "[{"]
        assert (err.line, err.column) == (2, opening[MAX_DEPTH] + 1)
    pickle.loads(pickle.dumps(err))  # the error crosses process boundaries (sweep workers)


@pytest.mark.parametrize(("text", "where"), DEEP[:2], ids=["arrays", "tables"])
def test_deep_nesting_in_a_sweep_file(text: str, where: str) -> None:
    with pytest.raises(SweepError) as caught:
        parse_sweep(f'scenario = "{HOUSE}"\nseeds = 1\n[set]\n{text}\n', "sweep.toml")
    assert "nested at most" in str(caught.value) and caught.value.line == 4


def test_brackets_in_strings_and_comments_do_not_count() -> None:
    deep = "[" * (MAX_DEPTH + 5)
    text = f'a = "{deep}"\nb = \'{deep}\'\nc = """\n{deep}"""\n# {deep}\nx = ' + "[" * 900
    with pytest.raises(ScenarioError) as caught:
        read_toml(text + "]" * 900, "s.toml")
    assert caught.value.line == 6


def test_the_deepest_real_keys_are_well_within_the_limit() -> None:
    # A sweep grid of arrays of visits: grid -> path -> values -> visits -> a visit.
    raw = read_toml('[grid]\n"person[1].visits" = [["08:00-09:00"], ["19:00-23:00"]]\n', "s")
    assert raw["grid"]["person[1].visits"][1] == ["19:00-23:00"]


def test_a_scenario_a_parent_or_a_policy_that_is_no_regular_file_is_refused_at_once(tmp_path):
    """A FIFO would block and /dev/zero never end: only a regular file of at most 1 MB is read
    (scenario files, their ``extends`` parents and policy files alike)."""
    import os

    from minisim.model import policies
    from minisim.scenario import load_scenario

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero")):
        with pytest.raises(ScenarioError, match="is not a regular file: not a scenario file"):
            load_scenario(path)
        with pytest.raises(policies.PolicyError, match="not a regular file"):
            policies.from_file(str(path))
    child = tmp_path / "child.toml"
    child.write_text(f'extends = "{fifo}"\n')
    with pytest.raises(ScenarioError, match="cannot read .*fifo.toml: not a regular file"):
        load_scenario(child)
    huge = tmp_path / "huge.toml"
    huge.write_text("# " + "x" * (1 << 20))
    with pytest.raises(ScenarioError, match="over 1 MB"):
        load_scenario(huge)


def test_an_unquoted_duration_gets_the_quotes_it_needs() -> None:
    with pytest.raises(ScenarioError) as caught:
        read_toml('name = "x"\nduration = 2d\n', "x.toml")
    assert 'durations are strings: "2d"' in str(caught.value) and caught.value.line == 2
    with pytest.raises(ScenarioError, match='durations are strings: "15 min"'):
        read_toml("jitter = 15 min  # a comment\n", "x.toml")
    with pytest.raises(ScenarioError) as other:
        read_toml("x = [1, 2\n", "x.toml")
    assert "durations are strings" not in str(other.value)
