"""What a run produces: one robot's tally (and, if kept, trajectory: both defined in
:mod:`minisim.measure.tally`), its learners' final state, the run's result.

Plain records, no SimPy: the summary, the figure series and the faces read these without
importing the simulation (the layering of docs/architecture: results sit below the runner).
"""

from __future__ import annotations

import attrs
import numpy as np

from minisim.measure.tally import Tally, Trajectory
from minisim.model.config import Scenario

__all__ = ["LearnerResult", "RobotResult", "RunResult", "Tally", "Trajectory"]


@attrs.define
class LearnerResult:
    """A learner's final state (``exploration``: its schedule, e.g. to recompute the
    temperature each step was chosen at)."""

    kind: str
    q: np.ndarray
    policy: list[int]
    real_updates: int
    planning_updates: int
    exploration: object = None


@attrs.define
class RobotResult:
    """What one robot lived: its streaming figures, its learners (one in twins mode) and, if
    asked for, every step (``trajectory``; None otherwise)."""

    name: str
    tally: Tally
    learners: dict[str, LearnerResult]
    trajectory: Trajectory | None = None


@attrs.define
class RunResult:
    """One run: its scenario, seed and mode, how far it got, and every robot's results."""

    scenario: Scenario
    seed: int
    mode: str
    sim_ms: int
    wall_seconds: float
    interrupted: bool
    robots: dict[str, RobotResult]
