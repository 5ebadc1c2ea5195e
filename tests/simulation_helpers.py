"""A whole run for the simulation tests (test_simulation*.py): its result and every record a
subscriber takes, the steps kept."""

from __future__ import annotations

from minisim.sim import simulation


def _collect(scenario, seed, **kw):
    records = []
    result = simulation.run(scenario, seed, subscribers=[records.append], keep_steps=True, **kw)
    return result, records
