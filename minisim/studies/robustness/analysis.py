"""From values to answers: per cell, the baselines, each learner's regret curves and their
summaries, the paired differences against the reference learner, and whether the learners can
be told apart at all (docs/model.md D-21 to D-25 define every figure).

Pure functions of the learning rows, the policy values and the oracle: nothing here runs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from minisim.measure.compare import (
    default_epsilon,
    paired_difference,
    policy_regret,
    probability_of_improvement,
    regret_area,
    time_to_epsilon,
)
from minisim.measure.metrics import mean_ci
from minisim.runner.policy_value import Policy
from minisim.studies.robustness.learning import policy_of
from minisim.studies.robustness.values import Values

#: A state counts as visited when it holds more than this share of a run's time.
VISITED = 0.01
#: The paired metrics, and whether lower is better.
PAIRED = ("final_regret", "area", "time_to_eps_h")


def _num(x: float | None) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def _mean_ci(xs: Sequence[float | None]) -> dict[str, Any]:
    mean, (low, high) = mean_ci([x for x in xs if x is not None and math.isfinite(x)])
    return {"value": _num(mean), "ci": [_num(low), _num(high)]}


def analyse_cell(
    *,
    learners: Sequence[str],
    reference: str,
    checkpoints_h: Sequence[float],
    epsilon_fraction: float,
    rows: Sequence[Mapping[str, Any]],
    values: Values,
    world: str,
    evaluation: Sequence[int],
    baselines: Mapping[str, Policy],
    seed: int = 0,
) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """One cell's summary (the ``learners`` and ``baselines`` of ``cells.json``) and its curve
    rows (``curves.csv``, without the cell's own columns). ``rows``: the cell's learning rows in
    seed order; ``baselines`` must hold ``oracle`` and ``random``."""

    def value(policy: Policy) -> float:
        return values.mean(world, evaluation, policy)

    base = {name: _mean_ci(values.series(world, evaluation, p)) for name, p in baselines.items()}
    oracle = base["oracle"]["value"]
    epsilon = default_epsilon(oracle, base["random"]["value"], epsilon_fraction)
    end_h = checkpoints_h[-1]
    curves: list[dict[str, Any]] = []
    per: dict[str, dict[str, list[float]]] = {
        lid: {"final_regret": [], "area": [], "time_to_eps_h": []} for lid in learners
    }
    met: list[tuple[str, float]] = []  # every policy the study meets, for the oracle's check
    for row in rows:
        for lid in learners:
            entry = row["learners"][lid]
            greedy = [value(policy_of(d)) for d in entry["policies"]]
            regret = policy_regret(oracle, greedy)
            for h, g, r, lived in zip(checkpoints_h, greedy, regret, entry["lived"], strict=True):
                curves.append(
                    {
                        "learner": lid,
                        "seed": row["seed"],
                        "checkpoint_h": h,
                        "greedy_value": g,
                        "policy_regret": r,
                        "lived_wellbeing": lived,
                        "lived_regret": None if lived is None else oracle - lived,
                    }
                )
            met += [
                (f"{lid} seed {row['seed_index']} at {h:g} h", g)
                for h, g in zip(checkpoints_h, greedy, strict=True)
            ]
            tte = time_to_epsilon(checkpoints_h, regret, epsilon)
            per[lid]["final_regret"].append(regret[-1])
            per[lid]["area"].append(regret_area(checkpoints_h, regret))
            # never within ε: censored at the run's end (a paired difference is then a bound)
            per[lid]["time_to_eps_h"].append(end_h if tte is None else tte)
            per[lid].setdefault("reached", []).append(tte is not None)
    out_learners: dict[str, Any] = {}
    ref = per[reference]
    ref_reached = list(ref["reached"])
    for k, lid in enumerate(learners):
        mine = per[lid]
        reached = mine.pop("reached")
        final = _mean_ci(mine["final_regret"])
        entry: dict[str, Any] = {
            "final_regret": final["value"],
            "final_regret_ci": final["ci"],
            "area": _mean_ci(mine["area"])["value"],
            "time_to_eps_h": _median_reached(mine["time_to_eps_h"], reached),
            "reached_eps": sum(reached),
            "seeds": len(reached),
            "paired_vs_reference": {},
        }
        if lid != reference:
            # pairs where either never reached ε: their difference is only a bound
            censored = sum(not (a and b) for a, b in zip(reached, ref_reached, strict=True))
            for metric in PAIRED:
                d = paired_difference(mine[metric], ref[metric], seed=seed + k)
                entry["paired_vs_reference"][metric] = {
                    "mean": _num(d.mean),
                    "ci": [_num(d.ci[0]), _num(d.ci[1])],
                }
            entry["paired_vs_reference"]["time_to_eps_h"]["censored"] = censored
            p = probability_of_improvement(mine["final_regret"], ref["final_regret"], seed=seed + k)
            entry["paired_vs_reference"]["probability_of_improvement"] = {
                "mean": _num(p.mean),
                "ci": [_num(p.ci[0]), _num(p.ci[1])],
            }
        out_learners[lid] = entry
    visited = _visited(learners, rows)
    for lid in learners:
        out_learners[lid]["visited"] = visited[lid]
        out_learners[lid]["indistinguishable_from"] = [
            other for other in learners if other != lid and _agree(lid, other, rows)
        ]
        out_learners[lid]["same_runs_as"] = [
            other
            for other in learners
            if other != lid and _same_runs(lid, other, rows, values, world, evaluation)
        ]
    met += [(f"baseline {name}", base[name]["value"]) for name in baselines if name != "oracle"]
    summary = {
        "baselines": base,
        "epsilon": epsilon,
        "learners": out_learners,
        "above_oracle": _above(met, base["oracle"]),
    }
    return summary, curves


def _median_reached(times: Sequence[float], reached: Sequence[bool]) -> float | None:
    """The median time to ε over the seeds, None when fewer than half reach ε."""
    if sum(reached) * 2 < len(reached):
        return None
    xs = sorted(t if r else math.inf for t, r in zip(times, reached, strict=True))
    n = len(xs)
    mid = xs[n // 2] if n % 2 else (xs[n // 2 - 1] + xs[n // 2]) / 2
    return _num(mid)


def _visited(learners: Sequence[str], rows: Sequence[Mapping[str, Any]]) -> dict[str, list[float]]:
    """Per learner, the share of time in each state, averaged over the seeds."""
    out = {}
    for lid in learners:
        shares = [row["learners"][lid]["visited"] for row in rows]
        out[lid] = [sum(col) / len(shares) for col in zip(*shares, strict=True)]
    return out


def _same_runs(
    a: str,
    b: str,
    rows: Sequence[Mapping[str, Any]],
    values: Values,
    world: str,
    evaluation: Sequence[int],
) -> bool:
    """Whether two learners' final greedy policies, in every learning household, have the same
    figures on every evaluation household: they live the same runs there (common random
    numbers), so whatever states they differ in, the evaluation never meets them."""
    for row in rows:
        pa = policy_of(row["learners"][a]["policies"][-1])
        pb = policy_of(row["learners"][b]["policies"][-1])
        for seed in evaluation:
            if values.figures(world, seed, pa) != values.figures(world, seed, pb):
                return False
    return True


def _agree(a: str, b: str, rows: Sequence[Mapping[str, Any]]) -> bool:
    """Whether two learners' final greedy policies agree, in every seed, on every state either
    of them spent more than :data:`VISITED` of its time in."""
    for row in rows:
        x, y = row["learners"][a], row["learners"][b]
        pa, pb = policy_of(x["policies"][-1]), policy_of(y["policies"][-1])
        for s in range(len(pa)):
            if max(x["visited"][s], y["visited"][s]) > VISITED and pa[s] != pb[s]:
                return False
    return True


def _above(met: Sequence[tuple[str, float]], oracle: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The policies that score above the oracle beyond its CI on the evaluation households."""
    high = oracle["ci"][1]
    if high is None:
        return []
    worst = sorted(((v, name) for name, v in met if v is not None and v > high), reverse=True)
    return [{"what": name, "value": v} for v, name in worst[:10]]
