"""``extends``: a scenario merged onto another file's, with every error located in its own file."""

from __future__ import annotations

from pathlib import Path

import pytest

from minisim.model.config import Fixed, Uniform
from minisim.scenario import ScenarioError, load_scenario, parse_scenario
from minisim.scenario.extends import MAX_CHAIN
from minisim.units import HOUR, SECOND

PARENT = """
name = "parent-name"
description = "the parent"
duration = "2d"

[model]
effects = "replace"
tick = "1s"

[model.behaviours.dance]
duration = { dist = "uniform", low = "20s", high = "60s" }

[perception.user]
miss_rate = 0.1
miss_length = "4s"

[[person]]
name = "Ana"
visits = ["08:00-09:00"]

[[person]]
name = "Luis"
visits = ["10:00-11:00"]
"""


def write(folder: Path, name: str, text: str) -> Path:
    path = folder / name
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def failure(path: Path, overrides: dict[str, object] | None = None) -> ScenarioError:
    with pytest.raises(ScenarioError) as caught:
        load_scenario(path, overrides)
    return caught.value


def test_tables_merge_key_by_key(tmp_path: Path) -> None:
    write(tmp_path, "parent.toml", PARENT)
    child = write(
        tmp_path,
        "child.toml",
        'extends = "parent.toml"\n[model]\ntick = "2s"\n[perception.user]\nmiss_rate = 0.2\n',
    )
    loaded = load_scenario(child)
    assert loaded.model.effects == "replace" and loaded.model.tick_ms == 2 * SECOND
    assert loaded.perception.user.miss_rate == 0.2
    assert loaded.perception.user.miss_ms == 4 * SECOND  # the parent's, kept
    assert loaded.duration_ms == 48 * HOUR and loaded.description == "the parent"
    assert [p.name for p in loaded.people] == ["Ana", "Luis"]


def test_arrays_and_distributions_replace_the_parents_whole(tmp_path: Path) -> None:
    write(tmp_path, "parent.toml", PARENT)
    child = write(
        tmp_path,
        "child.toml",
        'extends = "parent.toml"\n'
        '[model.behaviours.dance]\nduration = { dist = "fixed", value = "30s" }\n'
        '[[person]]\nname = "Eva"\nvisits = ["20:00-21:00"]\n',
    )
    loaded = load_scenario(child)
    assert [p.name for p in loaded.people] == ["Eva"]  # [[person]] replaced, not appended
    dance = loaded.model.behaviours[2]
    assert dance.duration == Fixed(value_ms=30 * SECOND)  # not merged with low/high


def test_name_defaults_to_the_childs_file_name(tmp_path: Path) -> None:
    write(tmp_path, "parent.toml", PARENT)
    child = write(tmp_path, "variant.toml", 'extends = "parent.toml"\n')
    assert load_scenario(child).name == "variant"
    named = write(tmp_path, "named.toml", 'extends = "parent.toml"\nname = "mine"\n')
    assert load_scenario(named).name == "mine"


def test_chains_resolve_relative_to_the_file_that_says_it(tmp_path: Path) -> None:
    write(tmp_path, "base/root.toml", '[model]\neffects = "replace"\n')
    write(tmp_path, "base/middle.toml", 'extends = "root.toml"\n[model]\ntick = "1s"\n')
    child = write(tmp_path, "runs/leaf.toml", 'extends = "../base/middle.toml"\nduration = "1h"\n')
    loaded = load_scenario(child)
    assert (loaded.model.effects, loaded.model.tick_ms, loaded.duration_ms) == (
        "replace",
        SECOND,
        HOUR,
    )
    assert [Path(p).name for p, _ in loaded.extends_sources] == ["middle.toml", "root.toml"]


def test_a_cycle_is_a_located_error(tmp_path: Path) -> None:
    a = write(tmp_path, "a.toml", 'extends = "b.toml"\n')
    write(tmp_path, "b.toml", 'extends = "a.toml"\n')
    err = failure(a)
    assert (Path(err.source).name, err.key) == ("b.toml", "extends")
    assert "cycle" in err.message and "a.toml -> " in err.message
    self_loop = write(tmp_path, "self.toml", 'extends = "self.toml"\n')
    assert "cycle" in failure(self_loop).message


def test_a_chain_too_long_is_a_located_error(tmp_path: Path) -> None:
    for i in range(MAX_CHAIN + 5):
        write(tmp_path, f"s{i}.toml", f'extends = "s{i + 1}.toml"\n')
    write(tmp_path, f"s{MAX_CHAIN + 5}.toml", 'duration = "1h"\n')
    assert load_scenario(tmp_path / "s6.toml").duration_ms == HOUR  # 32 files: fine
    err = failure(tmp_path / "s0.toml")
    assert err.key == "extends" and f"at most {MAX_CHAIN} files" in err.message


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ('"nope.toml"', "cannot read"),
        ("3", "found 3"),
        ('""', "found"),
        ('["a.toml"]', "an array of 1"),
    ],
)
def test_a_bad_extends_is_located_in_the_file_that_says_it(
    tmp_path: Path, value: str, expected: str
) -> None:
    child = write(tmp_path, "child.toml", f"extends = {value}\n")
    err = failure(child)
    assert (err.source, err.key) == (str(child), "extends")
    assert "expected the path of a scenario file" in err.message and expected in err.message


def test_an_inherited_error_names_the_file_holding_it(tmp_path: Path) -> None:
    parent = write(
        tmp_path,
        "parent.toml",
        '[perception.user]\nmiss_rate = 2\n[[person]]\nname = "A"\nvisits = ["08:00-08:00"]\n',
    )
    child = write(
        tmp_path, "child.toml", 'extends = "parent.toml"\n[perception.music]\nmiss_rate = 3\n'
    )
    found = {i.key: i.source for i in failure(child).issues}
    assert found == {
        "person[0].visits[0]": str(parent),
        "perception.user.miss_rate": str(parent),
        "perception.music.miss_rate": str(child),
    }


def test_a_syntax_error_in_the_parent_is_located_there(tmp_path: Path) -> None:
    parent = write(tmp_path, "parent.toml", 'name = "x"\n[model]\ntick = = 1\n')
    child = write(tmp_path, "child.toml", 'extends = "parent.toml"\n')
    err = failure(child)
    assert (err.source, err.line) == (str(parent), 3) and "invalid TOML" in err.message


def test_overrides_apply_after_the_merge(tmp_path: Path) -> None:
    write(tmp_path, "parent.toml", PARENT)
    child = write(tmp_path, "child.toml", 'extends = "parent.toml"\n')
    loaded = load_scenario(child, {"perception.user.miss_rate": 0.3, "person[1].name": "Bo"})
    assert loaded.perception.user.miss_rate == 0.3 and loaded.perception.user.miss_ms == 4000
    assert [p.name for p in loaded.people] == ["Ana", "Bo"]
    err = failure(child, {"perception.user.miss_rate": 5})
    assert (err.source, err.key) == (str(child), "perception.user.miss_rate")
    assert "from override perception.user.miss_rate = 5" in err.message
    err = failure(child, {"extends": "other.toml"})
    assert err.key == "extends" and "before overrides apply" in err.message


def test_reparsing_the_source_text_resolves_extends_again(tmp_path: Path) -> None:
    # What the Gymnasium env does to apply overrides to a loaded scenario.
    write(tmp_path, "parent.toml", PARENT)
    child = write(tmp_path, "child.toml", 'extends = "parent.toml"\n')
    loaded = load_scenario(child)
    again = parse_scenario(loaded.source_text, loaded.source_path, {"duration": "1h"})
    assert again.duration_ms == HOUR and again.people == loaded.people
    assert again.model == loaded.model and isinstance(again.model.behaviours[2].duration, Uniform)
