"""Sweep files checked with the scenario package's public checker: the same wording, overrides
blamed on the sweep's own keys, base scenarios that extend others."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from minisim.scenario import load_scenario
from minisim.scenario.checker import PathIndex, _covers
from minisim.studies.sweep.file import MAX_CELLS, SweepError, _same, _value_key, parse_sweep

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"
NOISY = SCENARIOS / "noisy-perception.toml"


def sweep_error(text: str) -> SweepError:
    with pytest.raises(SweepError) as caught:
        parse_sweep(f'scenario = "{NOISY}"\n' + text, "sweep.toml")
    return caught.value


def test_unknown_keys_are_worded_as_in_scenario_files() -> None:
    (issue,) = sweep_error("seeds = 2\nsedes = 3\n").issues
    assert issue.key == "sedes"
    assert issue.message.startswith('unknown key "sedes" (did you mean "seeds"?); expected one of ')


def test_a_scenario_key_at_the_top_is_told_where_it_goes() -> None:
    (issue,) = sweep_error('seeds = 2\nduraton = "2h"\n').issues
    assert issue.message.endswith(
        'a scenario\'s key ("duration"?) goes under [set] (every run) or [grid]'
    )
    for slip in ("sedes = 3", 'mdoe = "twins"', 'learner = ["q_learning"]', 'descripton = "x"'):
        (issue,) = sweep_error(f"seeds = 2\n{slip}\n").issues  # a sweep's own key: its own hint
        assert "[set]" not in issue.message and "did you mean" in issue.message, issue.message


def test_an_override_problem_is_blamed_on_the_sweep_key_without_the_loaders_note() -> None:
    (issue,) = sweep_error('seeds = 2\n[set]\n"perception.user.miss_rate" = 2\n').issues
    assert (issue.source, issue.key) == ("sweep.toml", 'set."perception.user.miss_rate"')
    assert "rejects this override" in issue.message and "expected a number" in issue.message
    assert "(from override" not in issue.message


def test_a_grid_key_every_value_fails_is_named_once_a_bad_value_by_its_index() -> None:
    (issue,) = sweep_error('seeds = 2\n[grid]\n"person[0].jiter" = ["5min", "20min"]\n').issues
    assert issue.key == 'grid."person[0].jiter"'
    assert "rejects every value" in issue.message and 'did you mean "jitter"' in issue.message
    issues = sweep_error('seeds = 2\n[grid]\n"perception.user.miss_rate" = [0.1, 2, 3]\n').issues
    assert [i.key for i in issues] == [
        'grid."perception.user.miss_rate"[1]',
        'grid."perception.user.miss_rate"[2]',
    ]
    assert all("rejects this value" in i.message for i in issues)


def test_a_base_scenario_that_extends_another() -> None:
    sweep = parse_sweep(
        f'scenario = "{NOISY}"\nseeds = 1\n[set]\nduration = "1h"\n'
        '[grid]\n"perception.user.miss_rate" = [0.1, 0.2]\n',
        "sweep.toml",
    )
    house = load_scenario(SCENARIOS / "lockdown-house.toml")
    assert [c.scenario.perception.user.miss_rate for c in sweep.cells] == [0.1, 0.2]
    assert all(c.scenario.people == house.people for c in sweep.cells)
    assert all(c.scenario.name == "noisy-perception" for c in sweep.cells)


# ------------------------------------------------------------------ checks that scale (issue 14)


def _values(n: int) -> str:
    return ", ".join(str(i / 10**7) for i in range(n))


def test_a_grid_of_a_million_cells_is_refused_at_once() -> None:
    axes = "".join(
        f'"perception.{k}" = [{_values(100)}]\n'
        for k in ("user.miss_rate", "user.false_rate", "music.miss_rate")
    )
    t0 = time.perf_counter()
    (issue,) = sweep_error(f"seeds = 1\n[grid]\n{axes}").issues
    assert time.perf_counter() - t0 < 5  # it checked no cell (at ~1 ms each: 17 minutes)
    assert issue.key == "grid"
    assert issue.message.startswith("1,000,000 cells (100 x 100 x 100): a sweep has at most")
    assert f"{MAX_CELLS:,}" in issue.message


def test_one_cell_over_the_limit_is_refused_a_small_grid_is_not() -> None:
    # (Checking MAX_CELLS cells takes seconds: the rule is the count, tested just above it.)
    over = MAX_CELLS // 2 + 1
    (issue,) = sweep_error(
        f'seeds = 1\n[grid]\n"perception.user.miss_rate" = [0.1, 0.2]\n'
        f'"perception.user.false_rate" = [{_values(over)}]\n'
    ).issues
    assert issue.message.startswith(f"{2 * over:,} cells (2 x {over}): a sweep has at most")
    small = parse_sweep(
        f'scenario = "{NOISY}"\nseeds = 1\n[grid]\n"perception.user.miss_rate" = [{_values(7)}]\n'
        f'"perception.user.false_rate" = [{_values(3)}]\n',
        "sweep.toml",
    )
    assert len(small.cells) == 21


def test_a_repeated_value_in_a_long_axis_is_found_in_one_pass() -> None:
    values = [str(i / 10**9) for i in range(20_000)]
    values[12_345] = "7e-9"  # the value at [7]
    t0 = time.perf_counter()
    issues = sweep_error(
        f'seeds = 1\n[grid]\n"perception.user.miss_rate" = [{", ".join(values)}]\n'
    ).issues
    assert time.perf_counter() - t0 < 5  # pairwise: 2·10⁸ comparisons
    assert [(i.key, i.message) for i in issues] == [
        (
            'grid."perception.user.miss_rate"[12345]',
            "the same value as [7]: give each value once",
        )
    ]


@pytest.mark.slow
def test_thousands_of_set_keys_are_checked_in_linear_time() -> None:
    keys = "".join(f'"x{i}.y" = 1\n' for i in range(5000))
    t0 = time.perf_counter()
    error = sweep_error(f"seeds = 1\n[set]\n{keys}")
    assert time.perf_counter() - t0 < 8  # pairwise overlap and blame checks took 21 s
    assert len(error.issues) == 5000
    assert [i.key for i in error.issues[:2]] == ['set."x0.y"', 'set."x1.y"']
    assert str(error).splitlines()[-1] == "… and 4980 more problems"


def test_overlapping_paths_are_still_refused() -> None:
    (issue,) = sweep_error(
        'seeds = 1\n[set]\n"perception.user" = { miss_rate = 0.1 }\n'
        '[grid]\n"perception.user.miss_rate" = [0.1, 0.2]\n'
    ).issues
    assert issue.key == 'grid."perception.user.miss_rate"'
    assert issue.message == 'overlaps set."perception.user.miss_rate": give each setting once'


_TOML_SCALARS = (
    st.booleans()
    | st.integers(-3, 3)
    | st.sampled_from([0.0, 1.0, -2.0, 0.5])
    | st.sampled_from(["a", "b", "1"])
)
_TOML_VALUES = st.recursive(
    _TOML_SCALARS,
    lambda inner: (
        st.lists(inner, max_size=3)
        | st.dictionaries(st.sampled_from(["dist", "low", "high"]), inner, max_size=2)
    ),
    max_leaves=6,
)


@pytest.mark.slow
@given(_TOML_VALUES, _TOML_VALUES)
def test_value_keys_agree_with_the_same_setting_rule(a, b) -> None:
    assert (_value_key(a) == _value_key(b)) == _same(a, b)
    if _same(a, b):
        assert hash(_value_key(a)) == hash(_value_key(b))


_PATHS = st.lists(
    st.sampled_from(["a", "b", "a.b", "a.c", "a.b.c", "a[0]", "a[0].b", "b[1]", "ab", "a.bc"]),
    max_size=6,
)


@pytest.mark.slow
@given(_PATHS, st.sampled_from(["", "a", "a.b", "a.b.c.d", "a[0]", "a[0].b.x", "ab", "b", "c"]))
def test_the_path_index_finds_what_the_pairwise_check_found(paths, key) -> None:
    expected = next((p for p in dict.fromkeys(paths) if _covers(p, key)), None)
    assert PathIndex(paths).first_overlap(key) == expected
