"""What a run produces: one robot's trajectory, its learners' final state, the run's result.

Plain records, no SimPy: the summary, the figure series and the faces read these without
importing the simulation (the layering of docs/architecture: results sit below the runner).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import attrs
import numpy as np

from minisim.config import Scenario

if TYPE_CHECKING:
    from minisim.tally import Tally


@attrs.define
class Trajectory:
    """One robot's real steps, one entry per executed behaviour (column lists, cheap to append).

    Kept only on request (``keep_steps``: tests, the Gymnasium env), since it grows with the run;
    the summary reads the run's :class:`~minisim.tally.Tally` instead.

    ``t_ms`` is the step's end; ``q_after[learner]`` holds Q(state, action) after that learner's
    update of the step (the series convergence metrics need, D-14).
    """

    t_ms: list[int] = attrs.field(factory=list)
    state: list[int] = attrs.field(factory=list)
    action: list[int] = attrs.field(factory=list)
    outcome: list[str] = attrs.field(factory=list)
    reward: list[float] = attrs.field(factory=list)
    duration_ms: list[int] = attrs.field(factory=list)
    next_state: list[int] = attrs.field(factory=list)
    q_after: dict[str, list[float]] = attrs.field(factory=dict)
    sample_t_ms: list[int] = attrs.field(factory=list)
    sample_wellbeing: list[float] = attrs.field(factory=list)

    def __len__(self) -> int:
        return len(self.t_ms)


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
