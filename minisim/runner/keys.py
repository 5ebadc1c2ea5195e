"""What identifies a run: a digest of its resolved scenario and its seed.

A results file recognises a run by what it ran, not by its position in a plan or the file it
came from: the name, description, path and text of the scenario file are left out, so renaming
or commenting a file keeps its runs, while changing any value the run depends on makes a new key
(and a resume refuses rows it does not plan).
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable

import attrs

from minisim.model.config import Scenario

#: Fixes that changed the results of some scenarios, each with a test of the scenarios it
#: changed: their digests change with it, so every cache of their runs (results files, study
#: units, oracles, calibration evaluations) is made again instead of mixing two models' results,
#: while every other scenario keeps its identity and its caches.
REVISIONS: tuple[tuple[str, Callable[[Scenario], bool]], ...] = (
    # D-19: a sensor within its hold no longer makes another sensor's loss, or a person's
    # coming and going, end the behaviour at once (each loss judged on its own length).
    ("D-19 each loss on its own (2026-12-24)", lambda s: s.model.track_hold_ms > 0),
)


def _calendars(scenario: Scenario) -> str:
    """The people's calendars (D-29), a start day by seed (D-30) and the :data:`REVISIONS` the
    scenario's runs have lived through, which the scenario's repr leaves out so that a scenario
    without them keeps the identity it had before they existed."""
    extra = "".join(
        f"|calendar {p.name}: {p.calendar!r}" for p in scenario.people if p.calendar is not None
    )
    if scenario.start_day != "fixed":  # D-30, left out of repr for the same reason
        extra += f"|start_day={scenario.start_day}"
    return extra + "".join(f"|revision {name}" for name, applies in REVISIONS if applies(scenario))


def scenario_digest(scenario: Scenario) -> str:
    """What a run depends on: the resolved scenario (not its file's name, path or comments)."""
    bare = attrs.evolve(scenario, name="", description="", source_path="", source_text="")
    return hashlib.sha256((repr(bare) + _calendars(scenario)).encode()).hexdigest()[:16]


def key_of(digest: str, seed: int) -> str:
    """A run's key from its scenario's digest and its seed."""
    return hashlib.sha256(f"{digest}:{seed}".encode()).hexdigest()[:16]


def run_key(scenario: Scenario, seed: int) -> str:
    """The key of running ``scenario`` with ``seed``."""
    return key_of(scenario_digest(scenario), seed)


def world_digest(scenario: Scenario) -> str:
    """What a policy's value depends on, but for how long it is measured: the household, the
    model and the sensors (not the learners, the duration, the metrics or the trace). An oracle
    found for one duration is the oracle of the same world for any other."""
    from minisim.model.config import Learning, Metrics, Trace

    bare = attrs.evolve(
        scenario,
        name="",
        description="",
        source_path="",
        source_text="",
        duration_ms=0,
        learning=Learning(),
        metrics=Metrics(),
        trace=Trace(),
    )
    return hashlib.sha256((repr(bare) + _calendars(scenario)).encode()).hexdigest()[:16]
