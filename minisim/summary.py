"""The machine-readable summary of a run (``PATH.summary.json``), built from a RunResult."""

from __future__ import annotations

from collections import Counter
from typing import Any

from minisim.events import FAILED, LOST, SUCCESS
from minisim.metrics import convergence_summary, policy_agreement, window_means
from minisim.results import RunResult, Trajectory
from minisim.spaces import BEHAVIOURS, PAPER_POLICY, STATE_LABELS


def _robot_figures(trajectory: Trajectory, end_ms: int, window_ms: int) -> dict[str, Any]:
    first, last = window_means(
        trajectory.sample_t_ms, trajectory.sample_wellbeing, end_ms, window_ms
    )
    outcomes = Counter(trajectory.outcome)
    hours = window_ms / 3_600_000
    tag = f"{hours:g}h"
    return {
        "actions": len(trajectory),
        "failures": outcomes[FAILED] + outcomes[LOST],
        "outcomes": {k: outcomes[k] for k in (SUCCESS, FAILED, LOST)},
        "wellbeing": {f"first_{tag}_mean": first, f"last_{tag}_mean": last},
    }


def _mean(xs: list[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return sum(vals) / len(vals) if vals else None


def summarize(result: RunResult) -> dict[str, Any]:
    """The summary dict: run identity, actions, failures, wellbeing windows and, per learner,
    its greedy policy beside the paper's (MODEL.md §9)."""
    scenario = result.scenario
    window = scenario.metrics.window_ms
    out: dict[str, Any] = {
        "scenario": scenario.name,
        "scenario_path": scenario.source_path,
        "seed": result.seed,
        "mode": result.mode,
        "sim_seconds": result.sim_ms / 1000,
        "wall_seconds": result.wall_seconds,
        "interrupted": result.interrupted,
        "window_seconds": window / 1000,
    }
    learners: dict[str, Any] = {}
    if result.mode == "shared":
        robot = result.robots["robot"]
        out.update(_robot_figures(robot.trajectory, result.sim_ms, window))
        out["acting"] = scenario.learning.acting
    for robot in result.robots.values():
        for lid, lr in robot.learners.items():
            entry = {
                "kind": lr.kind,
                "policy": {STATE_LABELS[s]: BEHAVIOURS[a] for s, a in enumerate(lr.policy)},
                "policy_agreement": policy_agreement(lr.policy, PAPER_POLICY),
                "wrong_states": [
                    STATE_LABELS[s] for s, a in enumerate(lr.policy) if a != PAPER_POLICY[s]
                ],
                "real_updates": lr.real_updates,
                "planning_updates": lr.planning_updates,
                **convergence_summary(
                    robot.trajectory.state,
                    robot.trajectory.action,
                    robot.trajectory.q_after[lid],
                    PAPER_POLICY,
                ),
                "q_table": lr.q.tolist(),
            }
            if result.mode == "twins":
                entry.update(_robot_figures(robot.trajectory, result.sim_ms, window))
            learners[lid] = entry
    if result.mode == "twins":
        # The run-level figures of twins mode are totals over the robots.
        out["actions"] = sum(e["actions"] for e in learners.values())
        out["failures"] = sum(e["failures"] for e in learners.values())
        keys = next(iter(learners.values()))["wellbeing"].keys() if learners else ()
        out["wellbeing"] = {k: _mean([e["wellbeing"][k] for e in learners.values()]) for k in keys}
    out["paper_policy"] = {STATE_LABELS[s]: BEHAVIOURS[a] for s, a in enumerate(PAPER_POLICY)}
    out["learners"] = learners
    return out
