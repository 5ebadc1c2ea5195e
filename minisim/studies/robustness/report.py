"""A study's outputs: ``cells.json`` and ``curves.csv`` for the user's own analysis, and
``report.md`` for a reader, from the analysed cells (:func:`.study.run_study`).

The formats are documented in ``docs/studies.md``; the key names of ``cells.json`` and the
columns of ``curves.csv`` are a promise to other tools, kept exactly.
"""

from __future__ import annotations

import calendar
import csv
import datetime as dt
import io
import os
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from minisim.runner import outputs
from minisim.studies.robustness.file import Study
from minisim.studies.robustness.households import Households
from minisim.studies.robustness.text import cell_label, ci, md_table, num, setting_text

CELLS = "cells.json"
CURVES = "curves.csv"
REPORT = "report.md"
#: The columns of ``curves.csv`` before the grid's keys.
CURVE_COLUMNS = (
    "world",
    "cell",
    "learner",
    "seed",
    "checkpoint_h",
    "greedy_value",
    "policy_regret",
    "lived_wellbeing",
    "lived_regret",
)
BASELINES = ("random", "best_constant", "paper", "oracle")


def cells_json(study: Study, cells: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """What ``cells.json`` holds: one object per (world, cell)."""
    sets = {w.name: dict(w.overrides) for w in study.worlds}
    out = []
    for c in cells:
        oracle = c["oracle"]
        out.append(
            {
                "world": c["world"],
                "cell": c["cell"],
                "settings": dict(c["settings"]),
                "world_set": sets.get(c["world"], {}),
                "oracle": {
                    "value": oracle["value"],
                    "ci": oracle["ci"],
                    "policy": oracle["policy"],
                    "search_value": oracle["search_value"],
                    "search_seeds": oracle["search_seeds"],
                    "evaluation_seeds": oracle["evaluation_seeds"],
                    "restarts": oracle["restarts"],
                },
                "baselines": {name: c["baselines"][name] for name in BASELINES},
                "epsilon": c["epsilon"],
                "learners": c["learners"],
                "above_oracle": c["above_oracle"],
            }
        )
    return out


def curves_csv(curves: Sequence[Mapping[str, Any]], grid_keys: Sequence[str]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([*CURVE_COLUMNS, *grid_keys])
    for row in curves:
        writer.writerow(
            ["" if row.get(k) is None else _csv_value(row.get(k)) for k in CURVE_COLUMNS]
            + [_csv_value(row.get(k)) for k in grid_keys]
        )
    return buf.getvalue()


def _csv_value(v: object) -> object:
    return repr(v) if isinstance(v, float) else v


def headline(
    cells: Sequence[Mapping[str, Any]], world: str, learners: Sequence[str], reference: str
) -> tuple[list[str], list[list[str]]]:
    """The headline table of one world: per perception setting, the oracle's value and per
    learner its final regret [CI], its time to ε and its paired difference from the
    reference [CI]."""
    header = ["perception", "oracle"]
    for lid in learners:
        header += [f"{lid} regret", f"{lid} t_ε (h)"]
        if lid != reference:
            header.append(f"{lid} Δ vs {reference}")
    rows = []
    for c in cells:
        if c["world"] != world:
            continue
        row = [cell_label(c), num(c["oracle"]["value"])]
        for lid in learners:
            e = c["learners"][lid]
            row.append(f"{num(e['final_regret'])} {ci(e['final_regret_ci'])}".strip())
            row.append(tte_text(e))
            if lid != reference:
                d = e["paired_vs_reference"]["final_regret"]
                row.append(f"{num(d['mean'])} {ci(d['ci'])}".strip())
        rows.append(row)
    return header, rows


def trend_notes(
    cells: Sequence[Mapping[str, Any]], world: str, learners: Sequence[str]
) -> list[str]:
    """The world's robustness in words: from its first perception setting to its last, the
    oracle's value and each learner's final regret and greedy value (oracle − regret)."""
    here = [c for c in cells if c["world"] == world]
    if len(here) < 2:
        return []
    first, last = here[0], here[-1]
    o0, o1 = first["oracle"]["value"], last["oracle"]["value"]
    if o0 is None or o1 is None:
        return []
    moves, fell = [], []
    for lid in learners:
        r0, r1 = first["learners"][lid]["final_regret"], last["learners"][lid]["final_regret"]
        if r0 is None or r1 is None:
            continue
        if r1 < r0:  # its value fell less than the oracle's, or rose
            rose = o1 - r1 >= o0 - r0
            fell.append(f"{lid}'s value {'rose' if rose else 'fell less'}")
        moves.append(f"{lid} {num(r0)} → {num(r1)} ({num(o0 - r0)} → {num(o1 - r1)})")
    if not moves:
        return []
    notes = [
        f"From `{cell_label(first)}` to `{cell_label(last)}` the oracle's value goes "
        f"{num(o0)} → {num(o1)}; each learner's final regret (and its greedy policy's value): "
        + "; ".join(moves)
        + "."
    ]
    if fell and o1 < o0:
        notes.append(
            "Regret is measured against each cell's own oracle, so it falls where the "
            "perception errors cost the best policy more than a learner's: the oracle's value "
            f"fell, {', '.join(fell)}."
        )
    return notes


def len_seeds(cell: Mapping[str, Any], lid: str) -> int:
    return int(cell["learners"][lid].get("seeds", 0))


def tte_text(entry: Mapping[str, Any]) -> str:
    """A learner's median time to ε and how many households reach ε: ``20 (9/10)``."""
    n = int(entry.get("seeds", 0))
    t = entry["time_to_eps_h"]
    of = f" ({entry.get('reached_eps', 0)}/{n})" if n else ""
    return ("never" if t is None else num(t, 0)) + of


def separation_notes(
    cells: Sequence[Mapping[str, Any]], learners: Sequence[str], world: str
) -> list[str]:
    """In words: where two learners' final greedy policies agree on every visited state, or
    live the same runs on every evaluation household."""
    notes = []
    for c in cells:
        if c["world"] != world:
            continue
        for key, words in (
            (
                "indistinguishable_from",
                "end with greedy policies that agree on every state visited more than 1 % of "
                "the time, in every learning household: their final values cannot differ here, "
                "whatever the table says of them.",
            ),
            (
                "same_runs_as",
                "end with greedy policies that live the same runs on every evaluation household, "
                "in every learning household (they differ only in states those runs never "
                "meet): their final regrets are equal by construction, not by a close race.",
            ),
        ):
            for g in _groups(learners, {lid: c["learners"][lid].get(key, []) for lid in learners}):
                if len(g) > 1:
                    names = ", ".join(g[:-1]) + f" and {g[-1]}"
                    notes.append(f"{cell_label(c)}: {names} {words}")
    return notes


def _groups(learners: Sequence[str], same: Mapping[str, Sequence[str]]) -> list[list[str]]:
    groups: list[list[str]] = []
    for lid in learners:
        group = next((g for g in groups if g[0] in same[lid]), None)
        if group is None:
            groups.append([lid])
        else:
            group.append(lid)
    return groups


def oracle_notes(cells: Sequence[Mapping[str, Any]], world: str) -> list[str]:
    """Restarts that end apart, policies scoring above the oracle, climbs reused."""
    notes = []
    for c in cells:
        if c["world"] != world:
            continue
        o = c["oracle"]
        apart = [r for r in o["restarts"] if r["apart"]]
        if apart:
            ends = ", ".join(f"{r['label']} {num(r['value'])}" for r in apart)
            notes.append(
                f"{cell_label(c)}: {len(apart)} of {len(o['restarts'])} restarts end more than "
                f"the oracle's CI below it ({num(o['value'])} {ci(o['ci'])}): {ends}. The "
                "landscape has local optima; the oracle is the best end found, not a proof."
            )
        for flag in c["above_oracle"]:
            notes.append(
                f"{cell_label(c)}: **{flag['what']} scores {num(flag['value'])}, above the "
                f"oracle's CI {ci(o['ci'])}** on the evaluation households: the search missed "
                "a better policy; treat this cell's regrets as upper bounds."
            )
    return notes


def _start_days(study: Study, world: str, households: Households) -> list[str]:
    """The weekdays a world's households start on, where they start by seed (D-30, D-31)."""
    cell = next((c for c in study.cells if c.world == world), None)
    if cell is None or cell.scenario.start_day != "by_seed":
        return []
    start = cell.scenario.start

    def days(seeds: Sequence[int]) -> str:
        counts = Counter((start + dt.timedelta(days=s % 7)).weekday() for s in seeds)
        return ", ".join(f"{calendar.day_abbr[d]} {counts[d]}" for d in sorted(counts))

    return [
        "Its households start by seed (D-30), spread over the week (D-31): the learning "
        f"households on {days(households.learning)}; the search households on "
        f"{days(households.search)}; the evaluation households on "
        f"{days(households.evaluation)}.",
        "",
    ]


def markdown(
    study: Study,
    cells: Sequence[Mapping[str, Any]],
    households: Households,
    *,
    command: str,
    digest: str,
    figures: Sequence[str] = (),
    wall_seconds: float | None = None,
    curves: Sequence[Mapping[str, Any]] = (),
) -> str:
    """The report (``curves``: the study's curve rows, for each learner's loss and the pairs
    beside the reference's)."""
    from minisim.studies.robustness import degradation

    learners, reference = study.learners, study.reference
    out = [f"# Study: {study.name}", ""]
    if study.description.strip():
        out += [study.description.strip(), ""]
    out += [
        f"Command: `{command}`  ",
        f"Study file: `{study.source}` (digest of what it runs: `{digest}`)",
        "",
        "Regret is the oracle's value minus the learner's greedy policy's value, in wellbeing "
        "points, both measured on the evaluation households with common random numbers; the "
        "final regret is at the last checkpoint, the CI over the learning households. t_ε is the "
        "median first checkpoint after which the regret stays within ε (n/N: households that "
        f"reach it); Δ is the paired difference from {reference} (negative: less regret). "
        "docs/studies.md defines every figure (docs/model.md D-21 to D-25).",
        "",
        f"Households, disjoint by construction (D-21): {len(households.learning)} learning, "
        f"{len(households.search)} search (the oracle's), {len(households.evaluation)} "
        "evaluation (every value reported); their seeds are in cells.json.",
        "",
    ]
    if study.warnings:  # what the command printed when it read the file, kept with the results
        out += ["Warnings (runnable, but perhaps not what was meant):", ""]
        out += [f"- {w}" for w in study.warnings] + [""]
    for world in study.worlds:
        here = [c for c in cells if c["world"] == world.name]
        if not here:
            continue
        sets = ", ".join(f"{k}={setting_text(v)}" for k, v in world.overrides.items())
        out += [
            f"## World `{world.name}`",
            "",
            # normpath: studies/../scenarios/x.toml reads as scenarios/x.toml
            f"Scenario `{os.path.normpath(world.scenario_path)}`"
            + (f", with {sets}" if sets else "")
            + ".",
            "",
            *_start_days(study, world.name, households),
            "### Final regret, time to ε and the paired difference",
            "",
            md_table(*headline(cells, world.name, learners, reference)),
            "",
            *[f"{n}\n" for n in trend_notes(cells, world.name, learners)],
            "### Baselines (value on the evaluation households [95 % CI])",
            "",
        ]
        header = ["perception", *BASELINES, "ε"]
        rows = [
            [
                cell_label(c),
                *[
                    f"{num(c['baselines'][b]['value'])} {ci(c['baselines'][b]['ci'])}".strip()
                    for b in BASELINES
                ],
                num(c["epsilon"], 2),
            ]
            for c in here
        ]
        out += [md_table(header, rows), ""]
        paired = _paired_rows(here, learners, reference)
        if paired:
            out += [
                f"### Paired against {reference} (learner − {reference}; 95 % paired bootstrap "
                "CIs)",
                "",
                md_table(
                    [
                        "perception",
                        "learner",
                        "Δ final regret",
                        "Δ area (point·h)",
                        "Δ t_ε (h)",
                        "P(less regret)",
                    ],
                    paired,
                ),
                "",
                f"P(less regret): how often the learner ends with less regret than {reference}, "
                "over every pair of their learning households (rliable's probability of "
                "improvement; a tie counts half), with its stratified bootstrap CI.",
                "",
            ]
        out += degradation.markdown(cells, curves, world.name, learners, reference)
        notes = separation_notes(cells, learners, world.name)
        out += ["### Can the learners be told apart here?", ""]
        out += [f"- {n}" for n in notes] or [
            "- In every cell the learners' final greedy policies differ on some state visited "
            "more than 1 % of the time."
        ]
        out.append("")
        onotes = oracle_notes(cells, world.name)
        if onotes:
            out += ["### The oracle's search", "", *[f"- {n}" for n in onotes], ""]
    if figures:
        out += ["## Figures", ""]
        out += [f"![{Path(f).stem}]({f})" for f in figures]
        out.append("")
    if wall_seconds is not None:
        out += [f"This invocation of the command took {wall_seconds:.0f} s.", ""]
    return "\n".join(out)


def _paired_rows(
    cells: Sequence[Mapping[str, Any]], learners: Sequence[str], reference: str
) -> list[list[str]]:
    rows = []
    for c in cells:
        for lid in learners:
            if lid == reference:
                continue
            p = c["learners"][lid]["paired_vs_reference"]
            rows.append(
                [
                    cell_label(c),
                    lid,
                    *[
                        f"{num(p[m]['mean'])} {ci(p[m]['ci'])}".strip()
                        for m in ("final_regret", "area")
                    ],
                    _tte_difference(p["time_to_eps_h"], len_seeds(c, lid)),
                    f"{num(p['probability_of_improvement']['mean'], 2)} "
                    f"[{num(p['probability_of_improvement']['ci'][0], 2)}, "
                    f"{num(p['probability_of_improvement']['ci'][1], 2)}]",
                ]
            )
    return rows


def _tte_difference(d: Mapping[str, Any], n: int) -> str:
    censored = d.get("censored", 0)
    if n and censored == n:
        return "– (censored: never both within ε)"
    text = f"{num(d['mean'])} {ci(d['ci'])}".strip()
    return text + (f" ({censored} of {n} pairs censored: a bound)" if censored else "")


def write(
    out: Path,
    study: Study,
    result: Mapping[str, Any],
    *,
    command: str,
    digest: str,
    figures: Sequence[str] = (),
    wall_seconds: float | None = None,
) -> None:
    """Write ``cells.json``, ``curves.csv`` and ``report.md`` into ``out`` (each atomically)."""
    cells = result["cells"]
    outputs.write_json(out / CELLS, cells_json(study, cells))
    outputs.write_text(out / CURVES, curves_csv(result["curves"], [a.path for a in study.axes]))
    outputs.write_text(
        out / REPORT,
        markdown(
            study,
            cells,
            result["households"],
            command=command,
            digest=digest,
            figures=figures,
            wall_seconds=wall_seconds,
            curves=result["curves"],
        ),
    )
