"""``report.md``: the claims table, which reading reproduces which claim, why the failing ones
fail (with figures measured from the runs), the calibrated reading, the policies' values and
the figures.

Text only, from what :mod:`.claims` and :mod:`.values` computed: changing the report's wording
touches no figure of ``claims.json`` or ``values.json``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

from minisim.runner import figure_series
from minisim.runner.figure_series import RunOutput
from minisim.studies.reproduction.claims import CAUSES, cause_of, verdicts
from minisim.studies.reproduction.values import VALUES


def format_number(x: object) -> str:
    """A figure as the claims tables print it: three significant digits, – for none."""
    if x is None:
        return "–"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def ci_text(row: Mapping[str, Any]) -> str:
    """A claim row's 95 % CI as ``[low, high]``, – when one run gives none."""
    low, high = row["ours_ci"]
    return "–" if low is None else f"[{format_number(low)}, {format_number(high)}]"


def holds_text(row: Mapping[str, Any]) -> str:
    """Whether a claim row holds: yes, no, or – when it could not be judged."""
    return {True: "yes", False: "no", None: "–"}[row["holds"]]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")  # state labels hold pipes


def report_markdown(
    scenario_name: str,
    seeds: int,
    table: Sequence[Mapping[str, Any]],
    figures: Mapping[str, Sequence[tuple[str, str]]] | None = None,
    evidence: Mapping[str, Sequence[str]] | None = None,
    values: Mapping[str, Any] | None = None,
    sections: Sequence[str] = (),
) -> str:
    """``report.md``: the claims under the default reading, which readings reproduce each, why
    the failing ones fail (``evidence``: measured figures per cause key), what the policies are
    worth (``values``: :func:`.values.policy_values`), the full table, and the figures (default
    beside the fixing variant)."""
    figures = figures or {}
    readings = list(dict.fromkeys(r["reading"] for r in table))
    judged = verdicts(table)
    first = readings[0]
    lines = [
        f"# Reproducing the paper's claims: {scenario_name}, {seeds} seeds per reading",
        "",
        f"Ours: the mean over the seeds under the `{first}` reading (docs/model.md as "
        "written when it is `default`) with its 95 % confidence interval. A claim holds when "
        "the whole interval satisfies it. Policy claims count agreement (of 16) with the "
        "paper's Fig. 7 policy. Readings are docs/model.md's alternatives where the paper is "
        "silent or contradicts itself.",
        "",
        "| claim | paper | ours | 95 % CI | holds | readings that reproduce it |",
        "|---|---|---|---|---|---|",
    ]
    for v in judged:
        r = v["row"]
        repro = ", ".join(v["holding"]) or "none"
        lines.append(
            f"| {_cell(v['claim'])} | {format_number(r['paper'])} | "
            f"{format_number(r['ours_mean'])} | {ci_text(r)} | {holds_text(r)} | {repro} |"
        )
    lines += ["", "## Which reading reproduces which claim", ""]
    lines += ["| claim | " + " | ".join(readings) + " |", "|---" * (len(readings) + 1) + "|"]
    for v in judged:
        cells = []
        for reading in readings:
            row = next(r for r in table if r["claim"] == v["claim"] and r["reading"] == reading)
            cells.append(f"{format_number(row['ours_mean'])} ({holds_text(row)})")
        lines.append(f"| {_cell(v['claim'])} | " + " | ".join(cells) + " |")
    failing = [v for v in judged if not v["row"]["holds"]]
    if failing:
        lines += ["", f"## Why claims fail under `{first}`", ""]
        for key in dict.fromkeys(cause_of(v["claim"]) for v in failing):
            lines.append(f"- {CAUSES[key]}")
            if key in (evidence or {}):
                head, *items = evidence[key]
                lines.append(f"  - Measured ({head}):")
                lines += [f"    - {item}" for item in items]
            for v in failing:
                if cause_of(v["claim"]) != key:
                    continue
                if v["holding"]:
                    where = "reproduced by " + ", ".join(f"`{r}`" for r in v["holding"])
                elif v["closest"]:
                    where = f"no reading reproduces it; nearest the paper: `{v['closest']}`"
                else:
                    where = "no reading reproduces it or comes nearer the paper"
                lines.append(f"  - *{v['claim']}*: {where}.")
    lines += list(sections)
    if values:
        lines += values_markdown(values)
    if figures:
        variants = []
        for v in failing:
            for reading in v["holding"] or [v["closest"]]:
                if reading and reading != first and reading not in variants:
                    variants.append(reading)
        shown = [first, *variants[:1]]
        lines += ["", "## Figures", ""]
        if len(shown) > 1:
            lines.append(
                f"`{first}` beside `{shown[1]}`, the first reading that reproduces (or comes "
                "closest to) a claim the default misses. Every reading's figures are listed after."
            )
            lines.append("")
        lines += ["| " + " | ".join(f"`{r}`" for r in shown) + " |", "|---" * len(shown) + "|"]
        for k in range(len(figures[first])):
            cells = [f"![{figures[r][k][0]}]({figures[r][k][1]})" for r in shown]
            lines.append("| " + " | ".join(cells) + " |")
        for reading in readings:
            if reading in figures and reading not in shown:
                links = ", ".join(f"[{cap}]({name})" for cap, name in figures[reading])
                lines += ["", f"- `{reading}`: {links}"]
    return "\n".join(lines) + "\n"


def _reward_scale(outputs: Sequence[RunOutput]) -> float | None:
    """The mean |Eq. 9 reward| per step after the warm-up, over the runs (shared mode)."""
    xs = [
        abs(o.summary["value"]["reward_per_step"])
        for o in outputs
        if (o.summary.get("value") or {}).get("reward_per_step") is not None
    ]
    return sum(xs) / len(xs) if xs else None


def calibrated_markdown(
    table: Sequence[Mapping[str, Any]],
    by_reading: Mapping[str, Sequence[RunOutput]],
    seeds: int,
) -> list[str]:
    """The calibrated reading's section: what it was fitted on, what holds on this report's
    households (which the search never saw), and for each claim it misses, why (measured)."""
    from minisim.studies.reproduction.readings import CALIBRATED, CALIBRATION

    rows = {r["id"]: r for r in table if r["reading"] == "calibrated"}
    if not rows:
        return []
    base = {r["id"]: r for r in table if r["reading"] == "default"}
    fitted = ", ".join(f"`{k} = {v}`" for k, v in CALIBRATED.items())
    targets = CALIBRATION["targets"]
    lines = [
        "",
        "## The calibrated reading",
        "",
        f"{fitted}: fitted by `minisim calibrate {CALIBRATION['file']}` "
        f"(`{CALIBRATION['scenario']}`, docs/model.md §13) on "
        + ", ".join(
            f"`{t}`" + (" (priority)" if t in CALIBRATION["priority"] else "") for t in targets
        )
        + f" over search households {CALIBRATION['search_seeds']}, validated there on fresh "
        f"households {CALIBRATION['validation_seeds']}. Here it runs on this report's {seeds} "
        "households, which the search never saw either. Every other claim is held out.",
        "",
        "| claim | role | paper | calibrated | 95 % CI | holds | default |",
        "|---|---|---|---|---|---|---|",
    ]
    for claim_id, r in rows.items():
        role = "target" if claim_id in targets else "held out"
        d = base.get(claim_id)
        lines.append(
            f"| {_cell(r['claim'])} | {role} | {format_number(r['paper'])} | "
            f"{format_number(r['ours_mean'])} | {ci_text(r)} | {holds_text(r)} | "
            + ("–" if d is None else f"{format_number(d['ours_mean'])} ({holds_text(d)})")
            + " |"
        )
    holding = [i for i, r in rows.items() if r["holds"]]
    missing = [i for i, r in rows.items() if not r["holds"]]
    lines += [
        "",
        f"Holds: {len(holding)} of {len(rows)} claims"
        + (f" ({', '.join(f'`{i}`' for i in holding)})" if holding else "")
        + f"; under `default`: {sum(bool(r['holds']) for r in base.values())} of {len(base)}.",
    ]
    if missing:
        lines += ["", "Why the claims it misses are out of reach of these two parameters:", ""]
    scale = {r: _reward_scale(by_reading.get(r, ())) for r in ("calibrated", "default")}
    for key in dict.fromkeys(cause_of(rows[i]["claim"]) for i in missing):
        claims_here = ", ".join(f"`{i}`" for i in missing if cause_of(rows[i]["claim"]) == key)
        lines.append(f"- {claims_here}: {CAUSES[key]}")
        mse, mse_base = rows.get("fig5_mse_dyna"), base.get("fig5_mse_dyna")
        if (
            key == "mse"
            and scale["calibrated"]
            and scale["default"]
            and mse
            and mse_base
            and mse["ours_mean"]
            and mse_base["ours_mean"]
        ):
            ratio = (scale["calibrated"] / scale["default"]) ** 2
            grown = mse["ours_mean"] / mse_base["ours_mean"]
            explained = 2 / 3 <= grown / ratio <= 3 / 2
            lines.append(
                f"  - Measured: the mean |reward| per step is {scale['calibrated']:.3g} "
                f"calibrated and {scale['default']:.3g} under `default` (squared: {ratio:.3g}×); "
                f"Dyna-Q+'s MSE is {mse['ours_mean']:.3g} against {mse_base['ours_mean']:.3g} "
                f"({grown:.3g}×). "
                + (
                    "The MSE moves with the reward's squared scale, so a fixed bound such as "
                    "0.01 is a statement about that scale (D-5's durations, D-18's time base) "
                    "as much as about learning."
                    if explained
                    else "The reward's scale does not explain the change: the MSE measures how "
                    "much Q(s, a*) still moves over the last 10 % of its executions, which "
                    "depends on how varied the rewards of a pair are in this world; neither "
                    "reading comes near 0.01."
                )
            )
        naive, learnt = rows.get("fig8a_naive"), rows.get("fig8b_learnt")
        if (
            key == "naive"
            and naive
            and learnt
            and None not in (naive["ours_mean"], learnt["ours_mean"])
        ):
            lines.append(
                f"  - Measured: the first window's wellbeing is {naive['ours_mean']:.3g} and the "
                f"last window's {learnt['ours_mean']:.3g}. Over every point the calibration "
                "evaluated the two rise together with the time base (its Pareto front), so the "
                "drive rates that let the learnt policy reach Fig. 8b's band also let a naive "
                "robot's wellbeing far above 30: these parameters cannot separate them."
            )
    return lines


def _value_cell(entry: Mapping[str, Any] | None) -> str:
    if not entry or entry.get("mean") is None:
        return "–"
    low, high = entry["ci"]
    if low is None:
        return f"{entry['mean']:.1f}"
    return f"{entry['mean']:.1f} [{low:.1f}, {high:.1f}]"


def values_markdown(values: Mapping[str, Any]) -> list[str]:
    """The report's section "What the learnt policies are worth" (lines)."""
    readings = values["readings"]
    lids = list(dict.fromkeys(lid for r in readings.values() for lid in r["learners"]))
    lines = ["", "## What the learnt policies are worth", ""]
    first = next(iter(readings.values()), {})
    judged_on = next(
        (
            e["judged_on"]
            for r in readings.values()
            for e in r["learners"].values()
            if "judged_on" in e
        ),
        None,
    )
    hours = first.get("duration_seconds")
    lines.append(
        "The value of a policy is the time-weighted mean wellbeing (Eq. 10) after the warm-up "
        "(`[metrics] warmup`), the figure `minisim evaluate` reports; mean [95 % CI] over the "
        "seeds. *Fig. 7* and *hand rule*: the paper's policy and the hand rule (which acts on "
        "the dominant deficit from the model's rates alone) evaluated on the runs' own "
        "households (seeds "
        + (f"{first['seeds'][0]}..{first['seeds'][-1]}" if first.get("seeds") else "–")
        + (f", {_duration_text(hours)} each" if hours else "")
        + ") with common random numbers. *Fig. 7, judged*: the same policy judged exactly as "
        "each run judges its learners. A learner's column is its greedy policy's "
        "`greedy_value` from the runs' summaries: each run evaluates it after the run on "
        + (
            f"{judged_on['households']} held-out households of "
            + _duration_text(judged_on["seconds"])
            if judged_on
            else "held-out households"
        )
        + " (seeds derived from the run's seed, never the runs' own), averaged over the seeds; "
        "compare it with *Fig. 7, judged*, measured on the same households."
    )
    lines.append("")
    with_oracle = any("oracle" in r for r in readings.values())
    head = ["reading", "Fig. 7", "hand rule", "Fig. 7, judged"]
    head += ["oracle", "oracle, judged"] if with_oracle else []
    head += [f"{lid} greedy" for lid in lids]
    lines += ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for reading, r in readings.items():
        cells = [
            f"`{reading}`",
            _value_cell(r.get("paper")),
            _value_cell(r.get("hand_rule")),
            _value_cell(r.get("paper_judged")),
        ]
        if with_oracle:
            cells += [_value_cell(r.get("oracle")), _value_cell(r.get("oracle_judged"))]
        cells += [_value_cell(r["learners"].get(lid, {}).get("greedy_value")) for lid in lids]
        lines.append("| " + " | ".join(cells) + " |")
    same = [reading for reading, r in readings.items() if r.get("hand_rule_agreement") == 16]
    if same:
        lines += [
            "",
            "The hand rule chooses Fig. 7's action in all 16 states under "
            + ", ".join(f"`{r}`" for r in same)
            + ": there its value is Fig. 7's.",
        ]
    missing = [reading for reading, r in readings.items() if "paper" not in r]
    if missing:
        lines += [
            "",
            "No policy values for " + ", ".join(f"`{r}`" for r in missing) + ": the "
            "reading's scenario could not be loaded again from its summaries.",
        ]
    regret = [
        (reading, lid, e["regret"])
        for reading, r in readings.items()
        for lid, e in r["learners"].items()
        if "regret" in e
    ]
    if regret:
        lines += ["", "Regret against the oracle the runs were given (oracle − greedy, paired):"]
        lines += [""] + [f"- `{rd}`, {lid}: {_value_cell(v)}" for rd, lid, v in regret]
    if with_oracle:
        lines += [
            "",
            "*oracle*: the best policy `minisim reproduce --oracle` found for the reading's "
            "world (`oracle-<reading>.json`: 4 search households × 1 day, the value on 4 fresh "
            "ones). Regret of each learner (*oracle, judged* − greedy value, paired on each "
            "run's held-out households):",
            "",
        ]
        for reading, r in readings.items():
            for lid, e in r["learners"].items():
                if "regret_vs_oracle_judged" in e:
                    cell = _value_cell(e["regret_vs_oracle_judged"])
                    lines.append(f"- `{reading}`, {lid}: {cell}")
    lines += [
        "",
        "**What policy agreement does and does not measure.** The policy claims above count "
        "the states (of 16) in which a learner's greedy policy picks Fig. 7's action. That "
        "measures how close the learner came to the paper's policy, not how good its policy "
        "is: Fig. 7 is not the optimum of the simulated house. Under the default model the "
        "oracle (`minisim oracle`, 4 households x 1 day) is 11 wellbeing points better than "
        "Fig. 7 and agrees with it in only 9 states, so a learner can lose agreement "
        "while it gains value, and a learner that reproduced Fig. 7 exactly would still leave "
        "those points on the table. A learner is therefore judged by the value of its greedy "
        "policy (the columns above) and by its regret against the oracle, the best policy a "
        "documented search finds for the reading's world. "
        + (
            "Both are above, per reading."
            if with_oracle
            else "The oracle is not computed here (it costs minutes per reading): "
            "`minisim reproduce --oracle` adds it, `minisim oracle SCENARIO --set KEY=VALUE ...` "
            "(the reading's overrides) finds it alone, and `minisim run SCENARIO --oracle "
            "oracle.json` reports each learner's `regret` and `oracle_agreement` beside "
            "`policy_agreement`."
        )
        + f" These numbers are in `{VALUES}`, with each learner's paired difference against "
        "*Fig. 7, judged* (`vs_fig7_judged`).",
    ]
    return lines


def _duration_text(seconds: float) -> str:
    """``seconds`` as a short duration for the report (1 d, 6 h)."""
    from minisim.units import format_duration

    return format_duration(int(round(seconds * 1000)))


def measured_evidence(by_reading: Mapping[str, Sequence[RunOutput]]) -> dict[str, list[str]]:
    """Figures from the runs that back the :data:`CAUSES` texts (keyed like them): a heading and
    one line per reading."""
    parts = []
    for reading, outputs in by_reading.items():
        temps, spreads = [], []
        for o in outputs:
            hourly = figure_series.learner_series(o.series, "temperature").get("dyna_q_plus", [])
            last_day = [t for t in hourly[-24:] if t is not None]
            if last_day:
                temps.append(sum(last_day) / len(last_day))
            q = o.summary["learners"].get("dyna_q_plus", {}).get("q_table")
            if q:
                spreads.append(sum(max(row) - min(row) for row in q) / len(q))
        if temps and spreads:
            t, d = sum(temps) / len(temps), sum(spreads) / len(spreads)
            parts.append(
                f"`{reading}`: temperature {t:.3g}, Q-row span {d:.3g}, best-to-worst odds "
                f"e^(span/T) = {math.exp(min(d / t, 700)):.3g}"
            )
    if not parts:
        return {}
    head = (
        "Dyna-Q+'s last simulated day: mean temperature of its steps, mean span (max − min) "
        "of its final Q rows, and the softmax odds of the best action against the worst"
    )
    return {"policy": [head, *parts]}
