"""Checking the paper's claims (§VI) over many seeds and several readings of the model.

A *reading* is a set of scenario overrides for a decision the paper leaves open (MODEL.md D-4,
D-9, D-13). Each reading runs the scenario for every seed (in worker processes, without traces),
keeps every run's summary, and turns them into claim rows: the paper's figure, ours as a mean
with a 95 % confidence interval over the seeds, and whether the claim holds.

:mod:`minisim.figures` draws Fig. 5 and Fig. 7 from the summaries; Fig. 6 and Fig. 8 (which need
the per-run series) are not drawn yet.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from scipy import stats

from minisim.spaces import LEARNER_IDS

_BOLTZMANN_FAST = {"kind": "boltzmann", "dr": -0.0069}

#: The readings the report compares; "default" is MODEL.md as written.
READINGS: dict[str, dict[str, object]] = {
    "default": {},
    "D-4 replace": {"model.effects": "replace"},
    "D-9 dr=-0.0069": {f"learners.{lid}.exploration": _BOLTZMANN_FAST for lid in LEARNER_IDS},
    "D-13 twins": {"learning.mode": "twins"},
}


def run_one(scenario_path: str, overrides: Mapping[str, object], seed: int) -> dict[str, Any]:
    """One run's summary (runs in a worker process: everything it needs is in its arguments)."""
    from minisim import simulation
    from minisim.scenario import load_scenario
    from minisim.summary import summarize

    scenario = load_scenario(scenario_path, dict(overrides))
    return summarize(simulation.run(scenario, seed))


def run_seeds(
    scenario_path: str | Path,
    overrides: Mapping[str, object],
    seeds: Sequence[int],
    workers: int | None = None,
    done: Callable[[int, dict[str, Any]], None] | None = None,
) -> list[dict[str, Any]]:
    """Every seed's summary, in seed order; ``done(seed, summary)`` as each finishes."""
    workers = workers or min(len(seeds), os.cpu_count() or 1)
    results: dict[int, dict[str, Any]] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(run_one, str(scenario_path), dict(overrides), s): s for s in seeds}
        for future in as_completed(futures):
            seed = futures[future]
            results[seed] = future.result()
            if done is not None:
                done(seed, results[seed])
    return [results[s] for s in seeds]


def mean_ci(values: Sequence[float]) -> tuple[float | None, tuple[float | None, float | None]]:
    """Mean and 95 % Student-t confidence interval (None where undefined)."""
    xs = [v for v in values if v is not None]
    if not xs:
        return None, (None, None)
    mean = sum(xs) / len(xs)
    if len(xs) < 2:
        return mean, (None, None)
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))
    half = stats.t.ppf(0.975, len(xs) - 1) * sd / math.sqrt(len(xs))
    return mean, (mean - half, mean + half)


def _span(values: Sequence[float]) -> tuple[float, float] | None:
    """The 95 % CI of the values' mean, or the mean itself when one value gives no interval."""
    mean, (low, high) = mean_ci(values)
    if mean is None:
        return None
    return (mean, mean) if low is None else (low, high)


def claims(summaries: Sequence[Mapping[str, Any]], reading: str) -> list[dict[str, Any]]:
    """The claims table of one reading (MODEL.md §9's figures to hold against).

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


def _fmt(x: object) -> str:
    if x is None:
        return "–"
    return f"{x:.3g}" if isinstance(x, float) else str(x)


def report_markdown(
    scenario_name: str,
    seeds: int,
    table: Sequence[Mapping[str, Any]],
    figures: Sequence[tuple[str, str]] = (),
) -> str:
    """``report.md``: one row per claim and reading."""
    lines = [
        f"# Reproducing the paper's claims: {scenario_name}, {seeds} seeds per reading",
        "",
        "Ours: mean over the seeds with its 95 % confidence interval. Readings are MODEL.md's "
        "alternatives (D-4 add/replace, D-9 temperature decay, D-13 protocol); `default` is "
        "MODEL.md as written. A claim holds when the whole interval satisfies it. The paper's "
        "policy claims use the agreement count (of 16) with its Fig. 7 policy.",
        "",
        "| claim | reading | paper | ours | 95 % CI | holds |",
        "|---|---|---|---|---|---|",
    ]
    for r in table:
        low, high = r["ours_ci"]
        ci = "–" if low is None else f"[{_fmt(low)}, {_fmt(high)}]"
        holds = {True: "yes", False: "no", None: "–"}[r["holds"]]
        claim = r["claim"].replace("|", "\\|")  # state labels hold pipes
        lines.append(
            f"| {claim} | {r['reading']} | {_fmt(r['paper'])} | {_fmt(r['ours_mean'])} "
            f"| {ci} | {holds} |"
        )
    if figures:
        lines += ["", "## Figures", ""]
        lines += [f"![{caption}]({name})\n" for caption, name in figures]
    return "\n".join(lines) + "\n"


def write_outputs(
    out: Path, scenario_name: str, seeds: int, by_reading: Mapping[str, Sequence[dict]]
) -> list[dict[str, Any]]:
    """Every run's summary under ``out/runs/<reading>/``, ``claims.json`` and ``report.md``."""
    table: list[dict[str, Any]] = []
    for reading, summaries in by_reading.items():
        folder = out / "runs" / reading.replace(" ", "_").replace("=", "")
        folder.mkdir(parents=True, exist_ok=True)
        for summary in summaries:
            path = folder / f"seed{summary['seed']}.summary.json"
            path.write_text(json.dumps(summary, indent=2) + "\n")
        table += claims(summaries, reading)
    (out / "claims.json").write_text(json.dumps(table, indent=2) + "\n")
    figures = _figures(out, scenario_name, by_reading)
    (out / "report.md").write_text(report_markdown(scenario_name, seeds, table, figures))
    return table


def _figures(
    out: Path, scenario_name: str, by_reading: Mapping[str, Sequence[dict]]
) -> list[tuple[str, str]]:
    """Fig. 5 per reading and Fig. 7 of the first seed per reading; (caption, file name)."""
    from minisim import figures

    made = []
    for reading, summaries in by_reading.items():
        slug = reading.replace(" ", "_").replace("=", "")
        name = f"fig5-{slug}.png"
        figures.fig5(summaries, out / name, f"{scenario_name}, {reading}: {len(summaries)} seeds")
        made.append((f"Fig. 5, {reading}: MSE and steps to converge (95 % CI)", name))
        name = f"fig7-{slug}.png"
        first = summaries[0]
        figures.fig7(
            first["learners"]["dyna_q_plus"]["q_table"],
            out / name,
            f"Dyna-Q+ final Q table, {reading}, seed {first['seed']}",
        )
        made.append((f"Fig. 7, {reading}: Dyna-Q+ final Q table, seed {first['seed']}", name))
    return made
