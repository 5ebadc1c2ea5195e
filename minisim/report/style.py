"""The colours every minisim figure shares, so a learner looks the same in a run's plot, the
reproduction's figures and a study's curves."""

from __future__ import annotations

#: One colour per learner.
COLOURS = {"q_learning": "#4c72b0", "q_lambda": "#c44e52", "dyna_q_plus": "#55a868"}
#: The baselines of a robustness study.
BASELINE_COLOURS = {
    "oracle": "#222222",
    "paper": "#8172b2",
    "best_constant": "#937860",
    "random": "#8c8c8c",
}
#: A learner or baseline with no colour of its own.
OTHER = "#dd8452"


def colour(name: str) -> str:
    return COLOURS.get(name) or BASELINE_COLOURS.get(name) or OTHER
