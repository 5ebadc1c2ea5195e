"""Checking the paper's claims (§VI) over many seeds and several readings of the model.

A *reading* is a set of scenario overrides for a decision the paper leaves open (docs/model.md D-4,
D-9, D-13). Each reading runs the scenario for every seed (in worker processes, without traces),
keeps every run's summary, and turns them into claim rows: the paper's figure, ours as a mean
with a 95 % confidence interval over the seeds, and whether the claim holds.

:mod:`minisim.figures` draws the figures from the summaries and the per-run series
(:mod:`minisim.figure_series`), which the workers send back with each summary.
"""

from __future__ import annotations

import math
import traceback
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs

from minisim import figure_series
from minisim.config import Scenario
from minisim.figure_series import RunOutput
from minisim.metrics import mean_ci
from minisim.readings import DEFAULT_READINGS, READINGS, slug
from minisim.spaces import LEARNER_IDS

__all__ = ["DEFAULT_READINGS", "READINGS", "claims", "run_readings", "write_outputs"]


RUNS = "runs.jsonl"


@attrs.frozen
class ReadingTask:
    """One (reading, seed) run of the reproduction, as a task of the shared executor: its row
    carries the run's summary and figure series (:mod:`minisim.figure_series`)."""

    key: str
    reading: str
    seed: int
    scenario: Scenario
    overrides: Mapping[str, object]

    def identity(self) -> dict[str, Any]:
        return {"run": self.key, "reading": self.reading, "seed": self.seed}

    def __call__(self) -> dict[str, Any]:
        from minisim import runner

        row = self.identity()
        spec = runner.RunSpec(self.scenario, self.seed, overrides=self.overrides, series=True)
        try:
            output = runner.execute(spec)
        except Exception as exc:
            tail = "".join(traceback.format_exception(exc))[-4000:]
            row.update(status="error", error=f"{type(exc).__name__}: {exc}", traceback=tail)
            return row
        row.update(status="ok", error=None, summary=output.summary, series=output.series)
        return row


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

    from minisim.runner import executor

    tasks = plan(scenario_path, readings, seeds)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / RUNS
        results = executor.ResultsFile.open(path, [t.key for t in tasks], resume=False)
        backend = executor.ProcessBackend(
            max(1, min(workers or executor.default_workers(), len(tasks)))
        )
        by_key = {t.key: t for t in tasks}

        def on_row(row: Mapping[str, Any]) -> None:
            if done is not None and row.get("status") == "ok":
                task = by_key[row["run"]]
                done(task.reading, task.seed, RunOutput(row["summary"], row["series"]))

        try:
            executor.run_all(tasks, results, backend, on_row=on_row)
        finally:
            results.close()
        rows, _ = executor.read_rows(path)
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

    def row(
        claim: str,
        paper: object,
        xs: Sequence[float],
        holds: Callable[[float, float], bool],
    ) -> None:
        mean, ci = mean_ci(xs)
        span = _span(xs)
        rows.append(
            {
                "claim": claim,
                "reading": reading,
                "paper": paper,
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
        46,
        values("dyna_q_plus", "convergence_steps_mean"),
        below_all("dyna_q_plus"),
    )
    row(
        "Q(lambda) converges in fewer steps than Q-learning",
        68,
        values("q_lambda", "convergence_steps_mean"),
        lambda low, high: "q_learning" in known and high < known["q_learning"][0],
    )
    row(
        "Q-learning converges in the most steps",
        75,
        values("q_learning", "convergence_steps_mean"),
        lambda low, high: all(low > s[1] for k, s in known.items() if k != "q_learning"),
    )
    row(
        "Dyna-Q+ MSE below 0.01",
        "< 0.01",
        values("dyna_q_plus", "mse_mean"),
        lambda low, high: high < 0.01,
    )
    row(
        "Q-learning MSE above 0.015",
        "> 0.015",
        values("q_learning", "mse_mean"),
        lambda low, high: low > 0.015,
    )
    row(
        "Q(lambda) MSE above 0.02",
        "> 0.02",
        values("q_lambda", "mse_mean"),
        lambda low, high: low > 0.02,
    )
    row(
        "Dyna-Q+ learns the paper's policy (Fig. 7)",
        16,
        values("dyna_q_plus", "policy_agreement"),
        lambda low, high: low >= 16,
    )
    for lid, state in (("q_learning", "learn|absent|off"), ("q_lambda", "play|absent|off")):
        # The paper's classical learners each get exactly one state wrong: the fraction of runs
        # in which that is so (a mean of 0/1 over the runs' summaries), in most runs.
        exact = [float(w == [state]) for w in values(lid, "wrong_states")]
        row(
            f"{lid} wrong only in {state} (fraction of runs)",
            1.0,
            exact,
            lambda low, high: low >= 0.5,
        )
    first = [next(iter(s["wellbeing"].values())) for s in summaries]
    last = [list(s["wellbeing"].values())[1] for s in summaries]
    row(
        "Wellbeing mostly below 30 while naive (first window)",
        "< 30",
        first,
        lambda low, high: high < 30,
    )
    row(
        "Wellbeing 60-85 once learnt (last window)",
        "60-85",
        last,
        lambda low, high: low >= 60 and high <= 85,
    )
    return rows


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


def _target(paper: object) -> tuple[float, float] | None:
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
    target, mean = _target(row["paper"]), row["ours_mean"]
    if target is None or mean is None:
        return math.inf
    low, high = target
    gap = max(low - mean, mean - high, 0.0)
    scale = max(abs(v) for v in target if math.isfinite(v)) or 1.0
    return gap / scale


def _fmt(x: object) -> str:
    if x is None:
        return "–"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def _ci(row: Mapping[str, Any]) -> str:
    low, high = row["ours_ci"]
    return "–" if low is None else f"[{_fmt(low)}, {_fmt(high)}]"


def _holds(row: Mapping[str, Any]) -> str:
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
) -> str:
    """``report.md``: the claims under the default reading, which readings reproduce each, why
    the failing ones fail (``evidence``: measured figures per cause key), the full table, and the
    figures (default beside the fixing variant)."""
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
            f"| {_cell(v['claim'])} | {_fmt(r['paper'])} | {_fmt(r['ours_mean'])} | {_ci(r)} "
            f"| {_holds(r)} | {repro} |"
        )
    lines += ["", "## Which reading reproduces which claim", ""]
    lines += ["| claim | " + " | ".join(readings) + " |", "|---" * (len(readings) + 1) + "|"]
    for v in judged:
        cells = []
        for reading in readings:
            row = next(r for r in table if r["claim"] == v["claim"] and r["reading"] == reading)
            cells.append(f"{_fmt(row['ours_mean'])} ({_holds(row)})")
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
) -> list[dict[str, Any]]:
    """Every run's summary under ``out/runs/<reading>/``, ``claims.json``, the figures and
    ``report.md`` (each written atomically)."""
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
    write_text(out / "report.md", report_markdown(scenario_name, seeds, table, figures, proof))
    return table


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
    from minisim.runner import executor

    workers = min(workers or executor.default_workers(), len(by_reading))
    if workers <= 1:
        return {r: _figures(out, scenario_name, r, o) for r, o in by_reading.items()}
    backend = executor.ProcessBackend(workers)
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
    from minisim import figures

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
