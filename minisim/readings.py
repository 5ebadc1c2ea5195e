"""The readings of the model ``minisim reproduce`` compares (docs/model.md's open decisions).

A reading is a set of scenario overrides (dotted keys) for a decision the paper leaves open or
contradicts itself on. A leaf module: the command line lists them without importing the
reproduction's numerics.
"""

from __future__ import annotations

from minisim.spaces import LEARNER_IDS

_BOLTZMANN_FAST = {"kind": "boltzmann", "dr": -0.0069}

#: The readings the report can compare; "default" is docs/model.md as written.
READINGS: dict[str, dict[str, object]] = {
    "default": {},
    "D-4 replace": {"model.effects": "replace"},
    "D-16 per-second drift": {"model.drift_unit": "second"},
    "D-9 dr=-0.0069": {f"learners.{lid}.exploration": _BOLTZMANN_FAST for lid in LEARNER_IDS},
    "D-13 twins": {"learning.mode": "twins"},
    "D-8 rest": {"model.reward_deficits": "rest"},
    "D-2 literal": {"model.stimulus_scale": 1},
}

#: What ``minisim reproduce`` runs without ``--readings``: the readings the issue and docs/model.md
#: single out (D-4, D-16, D-9, D-13); D-8 and D-2 on request.
DEFAULT_READINGS = [
    "default",
    "D-4 replace",
    "D-16 per-second drift",
    "D-9 dr=-0.0069",
    "D-13 twins",
]


def slug(reading: str) -> str:
    """A reading's name as a file-name part."""
    return reading.replace(" ", "_").replace("=", "")
