"""The fitted and the perfect-sensor readings of ``minisim reproduce``: what they set is what the
shipped files say, and perfect sensors perceive the truth at every change."""

from __future__ import annotations

from pathlib import Path

import pytest

from minisim import events as ev
from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.studies.calibration.file import load_calibration
from minisim.studies.reproduction.readings import (
    CALIBRATED,
    CALIBRATION,
    DEFAULT_READINGS,
    READINGS,
)

ROOT = Path(__file__).resolve().parent.parent
LOCKDOWN = ROOT / "scenarios/lockdown-house.toml"


def test_the_calibrated_reading_is_the_shipped_calibrated_scenario() -> None:
    shipped = load_scenario(ROOT / CALIBRATION["scenario"])
    reading = load_scenario(LOCKDOWN, CALIBRATED)
    assert shipped.model == reading.model
    assert shipped.people == reading.people and shipped.perception == reading.perception
    assert shipped.duration_ms == reading.duration_ms
    # ... and not the literal reading, which stays the lockdown house's default.
    assert reading.model != load_scenario(LOCKDOWN).model
    assert load_scenario(LOCKDOWN).model.drift_per_ms is None


def test_the_calibration_file_says_what_the_reading_was_fitted_on() -> None:
    cal = load_calibration(ROOT / CALIBRATION["file"])
    assert list(cal.targets) == CALIBRATION["targets"]
    assert list(cal.priority) == CALIBRATION["priority"]
    assert {p.key for p in cal.parameters} == set(CALIBRATED)
    assert f"{cal.seeds[0]}..{cal.seeds[-1]}" == CALIBRATION["search_seeds"]
    v = cal.validation_seeds
    assert f"{v[0]}..{v[-1]}" == CALIBRATION["validation_seeds"]
    # The report runs on seeds 0..N-1: fresh households for the calibrated reading too.
    assert min(cal.seeds) >= 100
    header = (ROOT / CALIBRATION["scenario"]).read_text()
    assert f"minisim calibrate {CALIBRATION['file']}" in header


@pytest.mark.slow
def test_perfect_sensors_perceive_the_truth_at_every_change() -> None:
    assert "perfect sensors" in DEFAULT_READINGS and "calibrated" in DEFAULT_READINGS
    noisy = load_scenario(LOCKDOWN, {"duration": "1d"})
    perfect = load_scenario(LOCKDOWN, {"duration": "1d", **READINGS["perfect sensors"]})
    seen: dict[str, list[ev.Perception]] = {"noisy": [], "perfect": []}
    for name, scenario in (("noisy", noisy), ("perfect", perfect)):
        records = seen[name]

        def keep(record: object, records: list = records) -> None:
            if isinstance(record, ev.Perception):
                records.append(record)

        simulation.run(scenario, seed=2, subscribers=[keep])
    assert seen["perfect"] and all(p.perceived == p.truth for p in seen["perfect"])
    assert any(p.perceived != p.truth for p in seen["noisy"])  # the test can fail
