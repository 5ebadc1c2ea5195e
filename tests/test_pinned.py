"""Pinned digests: the same scenario and seed give the same trace bytes and summary as when this
test was written. A refactoring that changes no behaviour keeps them; a change of the model or
of the trace's format updates them on purpose, saying so in its commit."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import attrs
import pytest

from minisim import runner
from minisim.scenario import load_scenario

SCENARIOS = Path(__file__).resolve().parent.parent / "scenarios"

#: (scenario, seed, mode, duration) -> (SHA-256 of the trace, SHA-256 of the summary's JSON)
PINNED = {
    ("lockdown-house.toml", 3, "shared", "12h"): (
        "f5447afd8ca90f6269685c7dc6efb53ee3e27f55046bfa04bf7042bf77cf9fbb",
        "80cf6662da59820181144bbfbc478b51b60804db565d49208b23f7685dc272be",
    ),
    ("noisy-perception.toml", 1, "twins", "6h"): (
        "58c59ac5bda3278182870ad24efa3ce1ebc0d31e554b5c9ee3a2f117d29958af",
        "ac4a4f9c48b6e528e225a17bba8b6beed183a0104f2b7216fcb1c87a065a3f26",
    ),
}


def _digests(tmp_path: Path, name: str, seed: int, mode: str, duration: str) -> tuple[str, str]:
    from minisim.units import parse_duration

    scenario = load_scenario(SCENARIOS / name)
    scenario = attrs.evolve(scenario, duration_ms=parse_duration(duration))
    trace = tmp_path / "run.mcap"
    out = runner.execute(runner.RunSpec(scenario, seed, mode=mode, trace=trace))
    # the host's time and the checkout's path are not the run's
    summary = {k: v for k, v in out.summary.items() if k not in ("wall_seconds", "scenario_path")}
    summary = json.dumps(summary, sort_keys=True).encode()
    return (
        hashlib.sha256(trace.read_bytes()).hexdigest(),
        hashlib.sha256(summary).hexdigest(),
    )


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(PINNED), ids=lambda c: f"{c[0]}-{c[2]}")
def test_trace_and_summary_digests_are_pinned(tmp_path, case):
    assert _digests(tmp_path, *case) == PINNED[case]
