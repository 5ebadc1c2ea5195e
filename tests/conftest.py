"""Shared builders: small scenarios made from the config records (no files needed)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import attrs
import pytest

from minisim.model.config import (
    HOUR,
    MINUTE,
    Exponential,
    Fixed,
    Perception,
    Person,
    Poisson,
    RateWindow,
    Scenario,
    Scripted,
    SensorNoise,
    Visit,
)


def household_scenario(**changes) -> Scenario:
    """Two scripted adults, one Poisson visitor, noise on both sensors: every process active."""
    people = (
        Person(
            "ana",
            Scripted(
                (
                    Visit(8 * HOUR + 30 * MINUTE, 10 * HOUR),
                    Visit(13 * HOUR, 15 * HOUR),
                    Visit(22 * HOUR, 30 * HOUR + 45 * MINUTE),
                ),
                jitter_ms=10 * MINUTE,
            ),
        ),
        Person(
            "ben", Scripted((Visit(9 * HOUR, 12 * HOUR), Visit(17 * HOUR, 19 * HOUR)), 5 * MINUTE)
        ),
        Person(
            "visitor",
            Poisson((RateWindow(10 * HOUR, 21 * HOUR, 1.0),), Exponential(mean_ms=20 * MINUTE)),
        ),
    )
    perception = Perception(
        user=SensorNoise(miss_rate=0.05, miss_ms=3000, false_rate=0.01, false_ms=2000),
        music=SensorNoise(miss_rate=0.02, miss_ms=2000, false_rate=0.01, false_ms=1500),
    )
    base = Scenario(name="test-house", people=people, perception=perception)
    return attrs.evolve(base, **changes)


def with_model(scenario: Scenario, **changes) -> Scenario:
    return attrs.evolve(scenario, model=attrs.evolve(scenario.model, **changes))


def fixed_durations(scenario: Scenario, ms: int) -> Scenario:
    behaviours = tuple(attrs.evolve(b, duration=Fixed(ms)) for b in scenario.model.behaviours)
    return with_model(scenario, behaviours=behaviours)


@pytest.fixture
def house() -> Scenario:
    return household_scenario()


@pytest.fixture
def no_user_cache(monkeypatch):
    """A test's oracles stay in its own folder (the user cache is tested on its own): the study
    tests' ``pytestmark = pytest.mark.usefixtures("no_user_cache")``."""
    monkeypatch.setenv("MINISIM_CACHE", "off")


LOCKDOWN = Path(__file__).resolve().parent.parent / "scenarios" / "lockdown-house.toml"


def start_long_run(out: Path, cwd: Path) -> subprocess.Popen:
    """``minisim run`` of the lockdown house for 2000 simulated days, in the background: a run
    that is still going when the test signals it."""
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "minisim",
            "run",
            str(LOCKDOWN),
            "--duration",
            "2000d",
            "--out",
            str(out),
            "--quiet",
        ],
        cwd=cwd,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
    )


def run_minisim(*args: object, cwd: Path) -> subprocess.CompletedProcess:
    """``python -m minisim ARGS`` as a user runs it, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "minisim", *map(str, args)],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
