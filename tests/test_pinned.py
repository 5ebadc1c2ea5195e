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
        "2bbfddec27ba58c57ef0379b15e292c82813bd0ee3fb0745e9359968946c6525",
        "80cf6662da59820181144bbfbc478b51b60804db565d49208b23f7685dc272be",
    ),
    ("poisson-household.toml", 5, "shared", "12h"): (
        "a497042351531bfcd456f45b64386a66a6999a1df074a260c284c7a58e1b4fd8",
        "efa58a97eb9d00186b85813d83c4a1d3efcd702ff6a0c1a890472069f5763acb",
    ),
    ("noisy-perception.toml", 1, "twins", "6h"): (
        "f7b5a2ce76516435b13efee6c2fcad9f9124e1e43634bdbdab5276d259ca8363",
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
