"""What the policies are worth (``values.json``): the paper's Fig. 7, the hand rule and the
learners' greedy policies, valued on the runs' households.

The claims count agreement with Fig. 7; these values say how good a policy is, which Fig. 7's
agreement does not (the report's section says why).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from minisim.measure.metrics import mean_ci
from minisim.model.config import Scenario
from minisim.runner.figure_series import RunOutput

#: The policy values' file in the output folder.
VALUES = "values.json"


def reading_scenarios(by_reading: Mapping[str, Sequence[RunOutput]]) -> dict[str, Scenario]:
    """Each reading's resolved scenario, loaded again from its first run's summary (the
    scenario file and the overrides it records): the scenario :func:`.plan.plan` gave its tasks.
    A reading whose scenario cannot be loaded again is left out (the report says so)."""
    from minisim.scenario import ScenarioError, load_scenario

    out = {}
    for reading, outputs in by_reading.items():
        if not outputs:
            continue
        summary = outputs[0].summary
        path = summary.get("scenario_path")
        if not path:
            continue
        try:
            out[reading] = load_scenario(path, dict(summary.get("overrides") or {}))
        except (ScenarioError, OSError):
            continue
    return out


def _value(mean_and_ci: tuple[float | None, tuple[float | None, float | None]]) -> dict[str, Any]:
    mean, (low, high) = mean_and_ci
    return {"mean": mean, "ci": [low, high]}


def policy_values(
    by_reading: Mapping[str, Sequence[RunOutput]],
    scenarios: Mapping[str, Scenario],
    run: Callable[[list[Any]], list[Mapping[str, Any]]] | None = None,
    oracles: Mapping[str, Sequence[int]] | None = None,
) -> dict[str, Any]:
    """``values.json``: per reading, the value (:mod:`minisim.runner.policy_value`) of the paper's
    Fig. 7
    policy and of the hand rule on the runs' own households (their seeds) for the runs'
    duration, with 95 % CIs over the seeds; the same two policies judged exactly as the runs
    judge their learners (:func:`minisim.runner.policy_value.judge`: each run's held-out
    households);
    and each learner's greedy value (the summaries' ``greedy_value``), its mean and CI over the
    seeds, beside its regret and oracle agreement when the runs had an oracle.

    ``run`` runs evaluation tasks (default :func:`minisim.runner.policy_value.run_here`, in this
    process). Readings that share a world (household, model, sensors) and a duration share one
    evaluation."""
    from minisim.model import policies as pol
    from minisim.model.spaces import PAPER_POLICY
    from minisim.runner import policy_value as ev
    from minisim.runner.keys import world_digest

    run = run or ev.run_here
    done: dict[tuple[str, int, int], dict[str, Any]] = {}
    readings: dict[str, Any] = {}
    for reading, outputs in by_reading.items():
        summaries = [o.summary for o in outputs]
        seeds = [int(s["seed"]) for s in summaries]
        entry: dict[str, Any] = {"seeds": seeds}
        scenario = scenarios.get(reading)
        if scenario is not None:
            metrics = scenario.metrics
            oracle = tuple((oracles or {}).get(reading, ())) or None
            world = (world_digest(scenario), scenario.duration_ms, metrics.warmup_ms, oracle)
            if world not in done:
                done[world] = _fixed_values(scenario, seeds, run, oracle)
            entry.update(done[world])
        entry["learners"] = _learner_values(summaries)
        fig7 = (entry.get("paper_judged") or {}).get("per_seed")
        best = (entry.get("oracle_judged") or {}).get("per_seed")
        for row in entry["learners"].values():
            mine = row.get("greedy_value", {}).get("per_seed")
            if fig7 and mine and len(mine) == len(fig7):
                # Paired: a run's learners and Fig. 7 judged on the same held-out households.
                diffs = [a - b for a, b in zip(mine, fig7, strict=True) if None not in (a, b)]
                row["vs_fig7_judged"] = _value(mean_ci(diffs))
            if best and mine and len(mine) == len(best):
                diffs = [b - a for a, b in zip(mine, best, strict=True) if None not in (a, b)]
                row["regret_vs_oracle_judged"] = _value(mean_ci(diffs))
        readings[reading] = entry
    return {
        "definition": (
            "value = time-weighted mean wellbeing (Eq. 10) after [metrics] warmup "
            "(minisim.runner.policy_value, minisim.measure.value). paper and hand_rule: on the "
            "runs' own "
            "households (seeds), for the runs' duration, paired per seed (common random "
            "numbers). *_judged and learners' greedy_value: on each run's held-out households "
            "(minisim.runner.policy_value.judge), mean over the runs' seeds; vs_fig7_judged: "
            "greedy "
            "value minus paper_judged, paired per seed. CIs: 95 % Student t over the seeds."
        ),
        "fig7_policy": pol.to_table(PAPER_POLICY),
        "readings": readings,
    }


def _fixed_values(
    scenario: Scenario,
    seeds: Sequence[int],
    run: Callable[[list[Any]], list[Any]],
    oracle: Sequence[int] | None = None,
) -> dict[str, Any]:
    """Fig. 7, the hand rule (and the oracle's policy, if given) in ``scenario``: on ``seeds``
    for its duration, and judged as a run with each seed judges its learners."""
    from minisim.model import policies as pol
    from minisim.model.spaces import PAPER_POLICY
    from minisim.runner import policy_value as ev

    hand = pol.hand_rule(scenario.model)
    labelled = [("paper", PAPER_POLICY), ("hand_rule", hand)]
    if oracle is not None:
        labelled.append(("oracle", tuple(oracle)))
    table = ev.Table()
    ev.evaluate_into(table, scenario, [p for _, p in labelled], seeds, run)
    rows = {r["label"]: r for r in ev.compare(table, labelled, seeds)}
    judged: dict[str, list[float | None]] = {label: [] for label, _ in labelled}
    for seed in seeds:
        figures = ev.judge(scenario, seed, dict(labelled))
        for label in judged:
            if label in figures:
                judged[label].append(figures[label]["greedy_value"]["mean"])
    out: dict[str, Any] = {
        "duration_seconds": scenario.duration_ms / 1000,
        "warmup_seconds": scenario.metrics.warmup_ms / 1000,
        "hand_rule_policy": pol.to_table(hand),
        "hand_rule_agreement": sum(a == b for a, b in zip(hand, PAPER_POLICY, strict=True)),
    }
    for label, row in rows.items():
        out[label] = {
            "mean": row["wellbeing"]["mean"],
            "ci": row["wellbeing"]["ci"],
            "per_seed": row["per_seed"],
        }
    out["hand_rule"]["vs_paper"] = {
        "mean": rows["hand_rule"]["vs_reference"]["mean"],
        "paired_ci": rows["hand_rule"]["vs_reference"]["paired_ci"],
    }
    for label, xs in judged.items():
        out[f"{label}_judged"] = {**_value(mean_ci(xs)), "per_seed": xs} if xs else None
    return out


def _learner_values(summaries: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """Each learner's greedy value (and regret, oracle agreement) over the runs' seeds."""
    lids = list(dict.fromkeys(lid for s in summaries for lid in s["learners"]))
    out: dict[str, Any] = {}
    for lid in lids:
        entries = [s["learners"].get(lid, {}) for s in summaries]

        def per_seed(key: str, entries: list = entries) -> list[float | None]:
            vals = [e.get(key) for e in entries]
            return [v["mean"] if isinstance(v, Mapping) else v for v in vals]

        row: dict[str, Any] = {}
        for key in ("greedy_value", "regret", "oracle_agreement", "policy_agreement"):
            xs = per_seed(key)
            if any(x is not None for x in xs):
                row[key] = {**_value(mean_ci(xs)), "per_seed": xs}
        judged_on = next((e["judged_on"] for e in entries if "judged_on" in e), None)
        if judged_on is not None:
            row["judged_on"] = judged_on
        out[lid] = row
    return out
