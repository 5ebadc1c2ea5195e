"""The machine-readable summary of a run (``PATH.summary.json``), built from a RunResult."""

from __future__ import annotations

from typing import Any

from minisim.events import FAILED, LOST, SUCCESS
from minisim.measure.metrics import (
    agreeing_states,
    average_convergence,
    common_states,
    series_convergence,
    tied_states,
)
from minisim.measure.tally import Tally
from minisim.model.spaces import BEHAVIOURS, PAPER_POLICY, STATE_LABELS
from minisim.sim.results import RobotResult, RunResult


def _robot_figures(tally: Tally, end_ms: int, window_ms: int) -> dict[str, Any]:
    if window_ms != tally.window_ms:
        raise ValueError(f"the tally kept {tally.window_ms} ms windows, not {window_ms}")
    first, last = tally.window_means(end_ms)
    outcomes = tally.outcomes
    hours = window_ms / 3_600_000
    tag = f"{hours:g}h"
    return {
        "actions": tally.actions,
        "failures": outcomes[FAILED] + outcomes[LOST],
        "outcomes": {k: outcomes[k] for k in (SUCCESS, FAILED, LOST)},
        "wellbeing": {f"first_{tag}_mean": first, f"last_{tag}_mean": last},
    }


def _hourly(robot: RobotResult, end_ms: int) -> dict[str, Any] | None:
    """The robot's per-hour series (:mod:`minisim.measure.hourly`), for ``minisim plot``: a picture
    of
    the whole run from the summary alone, no trace needed."""
    hourly = robot.tally.hourly
    return None if hourly is None else hourly.series(end_ms)


def _mean(xs: list[float | None]) -> float | None:
    vals = [x for x in xs if x is not None]
    return sum(vals) / len(vals) if vals else None


def summarize(result: RunResult) -> dict[str, Any]:
    """The summary dict: run identity, actions, failures, wellbeing windows and, per learner,
    its greedy policy beside the paper's and D-14's convergence figures (docs/model.md §9).

    ``policy_agreement`` counts the states whose argmax is unique and is Fig. 7's action;
    ``wrong_states`` lists the others, ``tied_states`` those of them whose greedy maximum is
    shared (never-updated states included). D-14's means cover the states listed in the
    run-level ``convergence_states_common``, the states whose a* ran for every learner; in
    twins mode each learner's means over its own states are kept under ``convergence_own``.
    """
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
        out.update(_robot_figures(robot.tally, result.sim_ms, window))
        out["acting"] = scenario.learning.acting
        out["hourly"] = _hourly(robot, result.sim_ms)
    # D-14's per-state figures of every learner, then the states all of them have: in shared
    # mode every learner lives the same steps, so that is each learner's own set; in twins mode
    # the learners' means are taken over it, so they compare like with like (docs/model.md §9).
    figures = {
        lid: series_convergence(robot.tally.d14[lid])
        for robot in result.robots.values()
        for lid in robot.learners
    }
    common = common_states(list(figures.values()))
    for robot in result.robots.values():
        for lid, lr in robot.learners.items():
            tied = tied_states(lr.q)
            agree = agreeing_states(lr.policy, PAPER_POLICY, tied)
            entry = {
                "kind": lr.kind,
                "policy": {STATE_LABELS[s]: BEHAVIOURS[a] for s, a in enumerate(lr.policy)},
                "policy_agreement": sum(agree),
                "wrong_states": [STATE_LABELS[s] for s, ok in enumerate(agree) if not ok],
                "tied_states": [STATE_LABELS[s] for s in tied],
                "real_updates": lr.real_updates,
                "planning_updates": lr.planning_updates,
                **average_convergence(figures[lid], common),
                "q_table": lr.q.tolist(),
            }
            if result.mode == "twins":
                entry["convergence_own"] = average_convergence(figures[lid])
                entry.update(_robot_figures(robot.tally, result.sim_ms, window))
                entry["hourly"] = _hourly(robot, result.sim_ms)
            learners[lid] = entry
    if result.mode == "twins":
        # The run-level figures of twins mode are totals over the robots.
        out["actions"] = sum(e["actions"] for e in learners.values())
        out["failures"] = sum(e["failures"] for e in learners.values())
        keys = next(iter(learners.values()))["wellbeing"].keys() if learners else ()
        out["wellbeing"] = {k: _mean([e["wellbeing"][k] for e in learners.values()]) for k in keys}
    out["convergence_states_common"] = [STATE_LABELS[s] for s in common]
    out["paper_policy"] = {STATE_LABELS[s]: BEHAVIOURS[a] for s, a in enumerate(PAPER_POLICY)}
    out["learners"] = learners
    return out
