"""Checking the paper's claims (§VI) over many seeds and several readings of the model.

A *reading* is a set of scenario overrides for a decision the paper leaves open (docs/model.md D-4,
D-9, D-13). Each reading runs the scenario for every seed (in worker processes, without traces),
keeps every run's summary, and turns them into claim rows: the paper's figure, ours as a mean
with a 95 % confidence interval over the seeds, and whether the claim holds.

:mod:`minisim.studies.reproduction.figures` draws the figures from the summaries and the per-run
series
(:mod:`minisim.runner.figure_series`), which the workers send back with each summary.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs

from minisim.measure.metrics import mean_ci
from minisim.model.config import Scenario
from minisim.model.spaces import LEARNER_IDS
from minisim.runner import figure_series
from minisim.runner.figure_series import RunOutput
from minisim.studies.reproduction.readings import DEFAULT_READINGS, READINGS, slug

__all__ = [
    "DEFAULT_READINGS",
    "READINGS",
    "claims",
    "policy_values",
    "run_readings",
    "write_outputs",
]


RUNS = "runs.jsonl"
VALUES = "values.json"


@attrs.frozen
class ReadingTask:
    """One (reading, seed) run of the reproduction, as a task of the shared executor: its row
    carries the run's summary and figure series (:mod:`minisim.runner.figure_series`)."""

    key: str
    reading: str
    seed: int
    scenario: Scenario
    overrides: Mapping[str, object]

    def identity(self) -> dict[str, Any]:
        return {"run": self.key, "reading": self.reading, "seed": self.seed}

    def __call__(self) -> dict[str, Any]:
        from minisim import runner

        spec = runner.RunSpec(self.scenario, self.seed, overrides=self.overrides, series=True)
        return runner.execute_row(
            self.identity(), spec, lambda o: {"summary": o.summary, "series": o.series}
        )


def plan(
    scenario_path: str | Path,
    readings: Mapping[str, Mapping[str, object]],
    seeds: Sequence[int],
) -> list[ReadingTask]:
    """Every (reading, seed) task, the twins readings first (several robots per run: the longest
    jobs, started early so both cores stay busy to the end). Raises ScenarioError on a reading
    whose overrides the scenario rejects; a task's key is the digest of what it runs, so a
    resume recognises a run by its scenario and seed, and refuses a changed scenario."""
    from minisim.runner.keys import run_key
    from minisim.scenario import load_scenario

    tasks = []
    for reading, overrides in readings.items():
        scenario = load_scenario(scenario_path, dict(overrides))
        for seed in seeds:
            key = f"{slug(reading)}/seed{seed}/{run_key(scenario, seed)}"
            tasks.append(ReadingTask(key, reading, seed, scenario, dict(overrides)))
    tasks.sort(key=lambda t: t.scenario.learning.mode != "twins")
    return tasks


def gather(
    rows: Iterable[Mapping[str, Any]], tasks: Sequence[ReadingTask], readings: Sequence[str]
) -> tuple[dict[str, list[RunOutput]], list[Mapping[str, Any]]]:
    """The finished runs of ``tasks`` per reading (in the order of ``readings``), in seed
    order, and the rows that failed."""
    by_key = {row["run"]: row for row in rows}
    by_reading: dict[str, list[RunOutput]] = {}
    failed = []
    for task in sorted(tasks, key=lambda t: t.seed):
        row = by_key.get(task.key)
        if row is None:
            continue
        if row.get("status") != "ok":
            failed.append(row)
            continue
        by_reading.setdefault(task.reading, []).append(RunOutput(row["summary"], row["series"]))
    return {r: by_reading[r] for r in readings if r in by_reading}, failed


def run_readings(
    scenario_path: str | Path,
    readings: Mapping[str, Mapping[str, object]],
    seeds: Sequence[int],
    workers: int | None = None,
    done: Callable[[str, int, RunOutput], None] | None = None,
) -> dict[str, list[RunOutput]]:
    """Every reading's runs, in seed order, on a local process pool, kept in memory (for
    scripts and benchmarks; ``minisim reproduce`` uses a resumable results file)."""
    import tempfile

    from minisim.runner import backends as bk
    from minisim.runner import executor
    from minisim.runner import results as rf

    tasks = plan(scenario_path, readings, seeds)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / RUNS
        results = rf.ResultsFile.open(path, [t.key for t in tasks], resume=False)
        backend = bk.ProcessBackend(max(1, min(workers or bk.default_workers(), len(tasks))))
        by_key = {t.key: t for t in tasks}

        def on_row(row: Mapping[str, Any]) -> None:
            if done is not None and row.get("status") == "ok":
                task = by_key[row["run"]]
                done(task.reading, task.seed, RunOutput(row["summary"], row["series"]))

        try:
            executor.run_all(tasks, results, backend, on_row=on_row)
        finally:
            results.close()
        rows, _ = rf.read_rows(path)
    by_reading, failed = gather(rows, tasks, list(readings))
    if failed:
        raise RuntimeError(f"{len(failed)} runs failed; first: {failed[0]['error']}")
    return by_reading


def _span(values: Sequence[float]) -> tuple[float, float] | None:
    """The 95 % CI of the values' mean, or the mean itself when one value gives no interval."""
    mean, (low, high) = mean_ci(values)
    if mean is None:
        return None
    return (mean, mean) if low is None else (low, high)


def claims(summaries: Sequence[Mapping[str, Any]], reading: str) -> list[dict[str, Any]]:
    """The claims table of one reading (docs/model.md §9's figures to hold against).

    A claim holds when the whole 95 % confidence interval of our mean satisfies it (the mean
    itself for a single run): a difference the seeds cannot resolve does not count as holding.
    """
    rows: list[dict[str, Any]] = []

    def values(lid: str, key: str) -> list[Any]:
        return [s["learners"][lid][key] for s in summaries]

    def row(claim: str, xs: Sequence[float], holds: Callable[[float, float], bool]) -> None:
        mean, ci = mean_ci(xs)
        span = _span(xs)
        rows.append(
            {
                "id": CLAIM_IDS[claim],
                "claim": claim,
                "reading": reading,
                "paper": PAPER_FIGURES[CLAIM_IDS[claim]],
                "ours_mean": mean,
                "ours_ci": list(ci),
                "holds": None if span is None else bool(holds(*span)),
            }
        )

    steps = {lid: _span(values(lid, "convergence_steps_mean")) for lid in LEARNER_IDS}
    known = {lid: span for lid, span in steps.items() if span is not None}

    def below_all(lid: str) -> Callable[[float, float], bool]:
        return lambda low, high: all(high < s[0] for k, s in known.items() if k != lid)

    row(
        "Dyna-Q+ converges in the fewest real steps (D-14)",
        values("dyna_q_plus", "convergence_steps_mean"),
        below_all("dyna_q_plus"),
    )
    row(
        "Q(lambda) converges in fewer steps than Q-learning",
        values("q_lambda", "convergence_steps_mean"),
        lambda low, high: "q_learning" in known and high < known["q_learning"][0],
    )
    row(
        "Q-learning converges in the most steps",
        values("q_learning", "convergence_steps_mean"),
        lambda low, high: all(low > s[1] for k, s in known.items() if k != "q_learning"),
    )
    row(
        "Dyna-Q+ MSE below 0.01",
        values("dyna_q_plus", "mse_mean"),
        lambda low, high: high < 0.01,
    )
    row(
        "Q-learning MSE above 0.015",
        values("q_learning", "mse_mean"),
        lambda low, high: low > 0.015,
    )
    row(
        "Q(lambda) MSE above 0.02",
        values("q_lambda", "mse_mean"),
        lambda low, high: low > 0.02,
    )
    row(
        "Dyna-Q+ learns the paper's policy (Fig. 7)",
        values("dyna_q_plus", "policy_agreement"),
        lambda low, high: low >= 16,
    )
    for lid, state in (("q_learning", "learn|absent|off"), ("q_lambda", "play|absent|off")):
        # The paper's classical learners each get exactly one state wrong: the fraction of runs
        # in which that is so (a mean of 0/1 over the runs' summaries), in most runs.
        exact = [float(w == [state]) for w in values(lid, "wrong_states")]
        row(
            f"{lid} wrong only in {state} (fraction of runs)",
            exact,
            lambda low, high: low >= 0.5,
        )
    first = [next(iter(s["wellbeing"].values())) for s in summaries]
    last = [list(s["wellbeing"].values())[1] for s in summaries]
    row(
        "Wellbeing mostly below 30 while naive (first window)",
        first,
        lambda low, high: high < 30,
    )
    row(
        "Wellbeing 60-85 once learnt (last window)",
        last,
        lambda low, high: low >= 60 and high <= 85,
    )
    return rows


#: Each claim's short id (``claims.json``'s ``id``; a calibration file names its targets by it).
CLAIM_IDS: dict[str, str] = {
    "Dyna-Q+ converges in the fewest real steps (D-14)": "fig5_steps_dyna_fewest",
    "Q(lambda) converges in fewer steps than Q-learning": "fig5_steps_qlambda_lt_qlearning",
    "Q-learning converges in the most steps": "fig5_steps_qlearning_most",
    "Dyna-Q+ MSE below 0.01": "fig5_mse_dyna",
    "Q-learning MSE above 0.015": "fig5_mse_qlearning",
    "Q(lambda) MSE above 0.02": "fig5_mse_qlambda",
    "Dyna-Q+ learns the paper's policy (Fig. 7)": "fig7_dyna_policy",
    "q_learning wrong only in learn|absent|off (fraction of runs)": "vi_qlearning_one_wrong_state",
    "q_lambda wrong only in play|absent|off (fraction of runs)": "vi_qlambda_one_wrong_state",
    "Wellbeing mostly below 30 while naive (first window)": "fig8a_naive",
    "Wellbeing 60-85 once learnt (last window)": "fig8b_learnt",
}


#: The paper's figure for each claim (§VI), as the claims table prints it.
PAPER_FIGURES: dict[str, object] = {
    "fig5_steps_dyna_fewest": 46,
    "fig5_steps_qlambda_lt_qlearning": 68,
    "fig5_steps_qlearning_most": 75,
    "fig5_mse_dyna": "< 0.01",
    "fig5_mse_qlearning": "> 0.015",
    "fig5_mse_qlambda": "> 0.02",
    "fig7_dyna_policy": 16,
    "vi_qlearning_one_wrong_state": 1.0,
    "vi_qlambda_one_wrong_state": 1.0,
    "fig8a_naive": "< 30",
    "fig8b_learnt": "60-85",
}


#: Why a claim may fail in simulation: the decisions that govern it (docs/model.md). The report
#: prints this beside every claim the default reading does not reproduce.
CAUSES: dict[str, str] = {
    "steps": (
        "Steps to converge count real executions of (s, a*) until Q(s, a*) settles (D-14). "
        "Q-learning and Q(λ) share α = 1/n(s,a) (D-10) and, in `shared` mode (D-13), the same "
        "transitions; Watkins's cut zeroes Q(λ)'s traces after every exploratory action, which "
        "is most actions at the printed temperatures (D-9), so the two series stay close."
    ),
    "mse": (
        "D-14's MSE is in squared reward units. Eq. 9's reward is a deficit change per second, "
        "so its scale is set by the behaviours' durations (D-5, not in the paper) and by how "
        "effects combine with the drift (D-4, D-16); the series starts at q_init = 0 (D-15). "
        "A fixed bound such as 0.01 depends on all of these."
    ),
    "policy": (
        "The best behaviour in a state depends on how effects combine with the drift (D-4: under "
        "`add` at most two drives can be held at ideal; under `replace` sleep outscores the "
        "Fig. 7 actions in most states) and on how long the robot explores: with dr = −0.002 "
        "(D-9) the temperature is still ≈ 13.5 after 1000 actions in a state."
    ),
    "naive": (
        "Under `replace` (D-4) and per-second drift (D-16) even near-random behaviour keeps "
        "most drives near ideal, so wellbeing is high from the first hours."
    ),
    "learnt": (
        "docs/model.md D-4: under `add` no share of time among the behaviours holds more "
        "than two of the four drives at ideal, so long-run wellbeing cannot pass about 50; "
        "under `replace` and D-16 sleep alone keeps all four near ideal and wellbeing "
        "saturates near 100. The paper's 60–85 lies between the readings."
    ),
}


def cause_of(claim: str) -> str:
    """The key of the :data:`CAUSES` entry that explains ``claim``."""
    for key, word in (("mse", "MSE"), ("steps", "steps"), ("naive", "naive"), ("learnt", "learnt")):
        if word in claim:
            return key
    return "policy"


def paper_interval(paper: object) -> tuple[float, float] | None:
    """The paper's figure as an interval for the mean ("< 0.01", "60-85", 46)."""
    if isinstance(paper, int | float):
        return float(paper), float(paper)
    text = str(paper).replace(" ", "")
    if text.startswith("<"):
        return -math.inf, float(text[1:])
    if text.startswith(">"):
        return float(text[1:]), math.inf
    if "-" in text:
        low, high = text.split("-")
        return float(low), float(high)
    return None


def closeness(row: Mapping[str, Any]) -> float:
    """How far a row's mean is from the paper's figure, relative to it (0 inside a bound)."""
    target, mean = paper_interval(row["paper"]), row["ours_mean"]
    if target is None or mean is None:
        return math.inf
    low, high = target
    gap = max(low - mean, mean - high, 0.0)
    scale = max(abs(v) for v in target if math.isfinite(v)) or 1.0
    return gap / scale


def format_number(x: object) -> str:
    if x is None:
        return "–"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def ci_text(row: Mapping[str, Any]) -> str:
    low, high = row["ours_ci"]
    return "–" if low is None else f"[{format_number(low)}, {format_number(high)}]"


def holds_text(row: Mapping[str, Any]) -> str:
    return {True: "yes", False: "no", None: "–"}[row["holds"]]


def _cell(text: str) -> str:
    return text.replace("|", "\\|")  # state labels hold pipes


def verdicts(table: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Per claim (in table order): the default reading's row, the readings that reproduce it and,
    when none does, the reading whose mean comes closest to the paper's figure."""
    claims_in_order = list(dict.fromkeys(r["claim"] for r in table))
    out = []
    for claim in claims_in_order:
        rows = [r for r in table if r["claim"] == claim]
        base = next((r for r in rows if r["reading"] == "default"), rows[0])
        holding = [r["reading"] for r in rows if r["holds"]]
        # Only a reading strictly nearer the paper than the default counts as closest.
        nearer = [r for r in rows if closeness(r) < closeness(base)]
        closest = min(nearer, key=closeness)["reading"] if nearer else None
        out.append({"claim": claim, "row": base, "holding": holding, "closest": closest})
    return out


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
    worth (``values``: :func:`policy_values`), the full table, and the figures (default beside
    the fixing variant)."""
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


def write_outputs(
    out: Path,
    scenario_name: str,
    seeds: int,
    by_reading: Mapping[str, Sequence[RunOutput]],
    workers: int | None = None,
    scenarios: Mapping[str, Scenario] | None = None,
    oracles: Mapping[str, Sequence[int]] | None = None,
) -> list[dict[str, Any]]:
    """Every run's summary under ``out/runs/<reading>/``, ``claims.json``, the figures,
    ``values.json`` (:func:`policy_values`) and ``report.md`` (each written atomically).

    ``scenarios``: each reading's resolved scenario (``plan()``'s ``task.scenario``); without
    it, a reading's scenario is loaded again from its runs' summaries (the scenario file and
    the overrides they record), as :func:`plan` loaded it. ``oracles``: each reading's oracle
    policy (``minisim reproduce --oracle``), valued beside Fig. 7 and the learners."""
    from minisim.runner.outputs import write_json, write_text

    table: list[dict[str, Any]] = []
    for reading, outputs in by_reading.items():
        folder = out / "runs" / slug(reading)
        summaries = [o.summary for o in outputs]
        for summary in summaries:
            write_json(folder / f"seed{summary['seed']}.summary.json", summary)
        table += claims(summaries, reading)
    write_json(out / "claims.json", table)
    figures = draw_figures(out, scenario_name, by_reading, workers)
    proof = measured_evidence(by_reading)
    worlds = dict(scenarios) if scenarios is not None else reading_scenarios(by_reading)
    values = policy_values(by_reading, worlds, oracles=oracles)
    write_json(out / VALUES, values)
    sections = calibrated_markdown(table, by_reading, seeds)
    write_text(
        out / "report.md",
        report_markdown(scenario_name, seeds, table, figures, proof, values, sections),
    )
    return table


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


# --------------------------------------------------------------------------------------------
# What the policies are worth: Fig. 7, the hand rule and the learners' greedy policies


def reading_scenarios(by_reading: Mapping[str, Sequence[RunOutput]]) -> dict[str, Scenario]:
    """Each reading's resolved scenario, loaded again from its first run's summary (the
    scenario file and the overrides it records): the scenario :func:`plan` gave its tasks.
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


def draw_figures(
    out: Path,
    scenario_name: str,
    by_reading: Mapping[str, Sequence[RunOutput]],
    workers: int | None = None,
) -> dict[str, list[tuple[str, str]]]:
    """Every reading's figures, one reading per local worker of the shared executor (matplotlib
    is single-threaded and a reading's five figures take about two seconds). Drawn on this
    machine even when the runs ran on Dask: the files belong in ``out``."""
    from minisim.runner import backends as bk

    workers = min(workers or bk.default_workers(), len(by_reading))
    if workers <= 1:
        return {r: _figures(out, scenario_name, r, o) for r, o in by_reading.items()}
    backend = bk.ProcessBackend(workers)
    try:
        futures = {
            r: backend.submit("main", _FigureTask(out, scenario_name, r, list(o)))
            for r, o in by_reading.items()
        }
        return {r: f.result() for r, f in futures.items()}
    finally:
        backend.close()


@attrs.frozen
class _FigureTask:
    out: Path
    scenario_name: str
    reading: str
    outputs: list[RunOutput]

    def __call__(self) -> list[tuple[str, str]]:
        return _figures(self.out, self.scenario_name, self.reading, self.outputs)


def _figures(
    out: Path, scenario_name: str, reading: str, outputs: Sequence[RunOutput]
) -> list[tuple[str, str]]:
    """One reading's figures; (caption, file name), in the same order for every reading."""
    from minisim.studies.reproduction import figures

    tag = slug(reading)
    summaries = [o.summary for o in outputs]
    series = [o.series for o in outputs]
    seed = summaries[0]["seed"]
    where = f"{scenario_name}, {reading}"
    made = []

    def add(kind: str, caption: str, draw: Callable[[Path], object]) -> None:
        name = f"{kind}-{tag}.png"
        draw(out / name)
        made.append((caption, name))

    add(
        "fig5",
        f"Fig. 5, {reading}: MSE and steps to converge (95 % CI)",
        lambda p: figures.fig5(summaries, p, f"{where}: {len(summaries)} seeds"),
    )
    add(
        "fig6",
        f"Fig. 6, {reading}: Q(s, a*) per real execution, seed {seed} and spread",
        lambda p: figures.fig6(series, p, f"{where}: Q(s, a*), seed {seed}; band 10-90 %"),
    )
    add(
        "fig7",
        f"Fig. 7, {reading}: Dyna-Q+ final Q table, seed {seed}",
        lambda p: figures.fig7(
            summaries[0]["learners"]["dyna_q_plus"]["q_table"],
            p,
            f"Dyna-Q+ final Q table, {reading}, seed {seed}",
        ),
    )
    add(
        "fig8",
        f"Fig. 8, {reading}: wellbeing, first 300 min and last 5 min",
        lambda p: figures.fig8(series, p, f"{where}: wellbeing, seed {seed} and spread"),
    )
    add(
        "learning",
        f"{reading}: temperature and action frequencies over time",
        lambda p: figures.learning(series, p, f"{where}: exploration, seed {seed}"),
    )
    return made
