"""The readings of the model ``minisim reproduce`` compares (docs/model.md's open decisions).

A reading is a set of scenario overrides (dotted keys) for a decision the paper leaves open or
contradicts itself on. A leaf module: the command line lists them without importing the
reproduction's numerics.
"""

from __future__ import annotations

from minisim.model.spaces import LEARNER_IDS

_BOLTZMANN_FAST = {"kind": "boltzmann", "dr": -0.0069}

#: The fitted reading (docs/model.md §13): what ``minisim calibrate
#: scenarios/calibrations/lockdown-fig8.toml`` chose, as in scenarios/lockdown-house-calibrated.toml
#: (a test keeps the two equal). Fitted for the lockdown house; on another scenario it is these
#: parameter values, not a fit.
CALIBRATED: dict[str, object] = {
    "model.drift_per": "528ms",
    "model.track_hold": "4497ms",
}
#: What the calibrated reading was fitted on and how (the report's section says it).
CALIBRATION = {
    "file": "scenarios/calibrations/lockdown-fig8.toml",
    "scenario": "scenarios/lockdown-house-calibrated.toml",
    "targets": ["fig8b_learnt", "fig8a_naive"],
    "priority": ["fig8b_learnt"],
    "search_seeds": "100..109",
    "validation_seeds": "1000..1019",
}
#: Perception without errors: no missed and no false detections on either sensor.
PERFECT_SENSORS: dict[str, object] = {
    f"perception.{sensor}.{rate}": 0.0
    for sensor in ("user", "music")
    for rate in ("miss_rate", "false_rate")
}

#: The readings the report can compare; "default" is docs/model.md as written.
READINGS: dict[str, dict[str, object]] = {
    "default": {},
    "D-4 replace": {"model.effects": "replace"},
    "D-16 per-second drift": {"model.drift_unit": "second"},
    "D-9 dr=-0.0069": {f"learners.{lid}.exploration": _BOLTZMANN_FAST for lid in LEARNER_IDS},
    "D-13 twins": {"learning.mode": "twins"},
    "D-8 rest": {"model.reward_deficits": "rest"},
    "D-2 literal": {"model.stimulus_scale": 1},
    "perfect sensors": PERFECT_SENSORS,
    "calibrated": CALIBRATED,
}

#: What ``minisim reproduce`` runs without ``--readings``: the readings the issue and docs/model.md
#: single out (D-4, D-16, D-9, D-13), perfect sensors and the calibrated reading; D-8 and D-2 on
#: request.
DEFAULT_READINGS = [
    "default",
    "D-4 replace",
    "D-16 per-second drift",
    "D-9 dr=-0.0069",
    "D-13 twins",
    "perfect sensors",
    "calibrated",
]


def slug(reading: str) -> str:
    """A reading's name as a file-name part."""
    return reading.replace(" ", "_").replace("=", "")
