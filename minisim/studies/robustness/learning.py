"""The learners' runs of a study: one twins run per (cell, learning household), every learner in
its own copy of the same household (D-13), their greedy policies frozen at every checkpoint.

A task holds its resolved scenario and seed, so a worker reads no file and every backend gives
the same row. The row keeps, per learner: the greedy policy at each checkpoint, t = 0 (before
any learning) included, as its 16-letter digest; the wellbeing its own robot lived in the window
ending at each checkpoint (None at t = 0; the mean of the window's hourly means: every full hour
holds the same number of samples); the share of time spent in each perceived state; and the
states whose greedy action is a tie at the end.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import attrs

from minisim.measure.metrics import tied_states
from minisim.model.config import HOUR, Scenario
from minisim.runner.policy_value import policy_digest, policy_of

__all__ = ["LearningTask", "policy_of", "run_learning", "window_means"]


def window_means(hourly: Sequence[float | None], every_h: int, n: int) -> list[float | None]:
    """Means of the hourly means in each window of ``every_h`` hours, for ``n`` windows (None
    for a window with no complete hour)."""
    out = []
    for k in range(n):
        xs = [x for x in hourly[k * every_h : (k + 1) * every_h] if x is not None]
        out.append(sum(xs) / len(xs) if xs else None)
    return out


@attrs.frozen
class LearningTask:
    """One (cell, learning household): a twins run of the study's learners with checkpoints."""

    key: str
    world: str
    cell: int
    seed_index: int
    seed: int
    scenario: Scenario
    checkpoint_ms: int

    def identity(self) -> dict[str, Any]:
        return {
            "run": self.key,
            "world": self.world,
            "cell": self.cell,
            "seed_index": self.seed_index,
            "seed": self.seed,
        }

    def __call__(self) -> dict[str, Any]:
        row = self.identity()
        wall0 = time.perf_counter()
        try:
            row.update(status="ok", error=None, learners=run_learning(self))
        except Exception as exc:
            from minisim.runner.executor import error_fields

            row.update(error_fields(exc))
        row["wall_seconds"] = time.perf_counter() - wall0
        return row


def run_learning(task: LearningTask) -> dict[str, dict[str, Any]]:
    """The run of ``task``: per learner its checkpoints' policies, lived windows, visits."""
    from minisim.runner.engine import use_kernel
    from minisim.sim.simulation import Simulation

    engine = "kernel" if use_kernel() else "simpy"  # the same run to the bit
    sim = Simulation(task.scenario, task.seed, mode="twins", engine=engine)
    end = task.scenario.duration_ms
    # t = 0: the greedy policy before any learning (every state a tie, broken towards sleep)
    checkpoints = list(range(0, end + 1, task.checkpoint_ms))
    policies: dict[str, list[str]] = {name: [] for name in sim.worlds}
    for t in checkpoints:
        sim.advance(t)
        for name, world in sim.worlds.items():
            (_, learner) = world.learners[0]
            policies[name].append(policy_digest(learner.greedy_policy()))
    sim.finish()
    result = sim.result()
    out = {}
    every_h = task.checkpoint_ms // HOUR
    for name, robot in result.robots.items():
        tally = robot.tally
        hourly = tally.hourly.series(result.sim_ms)["wellbeing"]["mean"]
        state_ms = tally.state_ms
        total = sum(state_ms) or 1
        learner = robot.learners[name]
        out[name] = {
            "policies": policies[name],
            "lived": [None, *window_means(hourly, every_h, len(checkpoints) - 1)],
            "visited": [ms / total for ms in state_ms],
            "tied": tied_states(learner.q),
        }
        tally.close()
    return out
