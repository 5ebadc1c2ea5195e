"""Sweep files checked with the scenario package's public checker: the same wording, overrides
blamed on the sweep's own keys, base scenarios that extend others."""

from __future__ import annotations

from pathlib import Path

import pytest

from minisim.scenario import load_scenario
from minisim.sweep_file import SweepError, parse_sweep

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


def test_an_override_problem_is_blamed_on_the_sweep_key_without_the_loaders_note() -> None:
    (issue,) = sweep_error('seeds = 2\n[set]\n"perception.user.miss_rate" = 2\n').issues
    assert (issue.source, issue.key) == ("sweep.toml", 'set."perception.user.miss_rate"')
    assert "rejects this override" in issue.message and "expected a number" in issue.message
    assert "(from override" not in issue.message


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
