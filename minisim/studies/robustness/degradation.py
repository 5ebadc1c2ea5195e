"""How much a learner loses as perception gets worse, and how every pair of learners compares:
paired over the learning households, from the study's curves alone.

The headline table compares each learner with the reference in one cell. The robustness
question also asks, of each learner, how much its own final policy loses from the world's
first setting (its cleanest perception) to each other one, and how two learners that are not
the reference compare. Every cell of a world runs the same learning households (D-21), so both
are paired differences per household, with the same bootstrap as the headline (D-25).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from typing import Any

from minisim.measure.compare import paired_difference
from minisim.studies.robustness.text import cell_label, ci, md_table, num


def final_values(
    curves: Sequence[Mapping[str, Any]], world: str
) -> dict[tuple[int, str], dict[int, float]]:
    """Per (cell, learner) of ``world``: each learning household's greedy value at the last
    checkpoint."""
    last: dict[tuple[int, str], dict[int, tuple[float, float]]] = {}
    for row in curves:
        if row["world"] != world or row["greedy_value"] is None:
            continue
        key, seed, h = (int(row["cell"]), row["learner"]), int(row["seed"]), row["checkpoint_h"]
        held = last.setdefault(key, {}).get(seed)
        if held is None or h >= held[0]:
            last[key][seed] = (h, float(row["greedy_value"]))
    return {key: {s: v for s, (_, v) in by.items()} for key, by in last.items()}


def _paired(x: Mapping[int, float], y: Mapping[int, float], seed: int) -> dict[str, Any]:
    seeds = sorted(set(x) & set(y))
    d = paired_difference([x[s] for s in seeds], [y[s] for s in seeds], seed=seed)

    def num(v: float) -> float | None:
        return None if math.isnan(v) else v

    return {"mean": num(d.mean), "ci": [num(d.ci[0]), num(d.ci[1])], "households": d.n}


def losses(
    cells: Sequence[Mapping[str, Any]],
    curves: Sequence[Mapping[str, Any]],
    world: str,
    learners: Sequence[str],
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Per later cell of ``world``: each learner's final greedy value there minus in the
    world's first cell (negative: it lost), paired per learning household, beside the oracle's
    own change (the best policy's, on the evaluation households)."""
    here = [c for c in cells if c["world"] == world]
    if len(here) < 2:
        return []
    values = final_values(curves, world)
    first = here[0]
    out = []
    for k, cell in enumerate(here[1:], 1):
        row: dict[str, Any] = {
            "cell": cell["cell"],
            "oracle": cell["oracle"]["value"] - first["oracle"]["value"],
        }
        for j, lid in enumerate(learners):
            row[lid] = _paired(
                values.get((cell["cell"], lid), {}),
                values.get((first["cell"], lid), {}),
                seed=seed + 100 * k + j,
            )
        out.append(row)
    return out


def pairs(
    cells: Sequence[Mapping[str, Any]],
    curves: Sequence[Mapping[str, Any]],
    world: str,
    learners: Sequence[str],
    reference: str,
    seed: int = 0,
) -> list[dict[str, Any]]:
    """Per cell of ``world``, every pair of learners neither of which is the reference: the
    first's final regret minus the second's (negative: the first ends closer to the oracle)."""
    others = [lid for lid in learners if lid != reference]
    values = final_values(curves, world)
    out = []
    for k, cell in enumerate(c for c in cells if c["world"] == world):
        for j, (a, b) in enumerate(itertools.combinations(others, 2)):
            # regret = oracle - value, the oracle the same for both: regret a - b = value b - a
            d = _paired(
                values.get((cell["cell"], b), {}),
                values.get((cell["cell"], a), {}),
                seed=seed + 1000 + 10 * k + j,
            )
            out.append({"cell": cell["cell"], "a": a, "b": b, **d})
    return out


def markdown(
    cells: Sequence[Mapping[str, Any]],
    curves: Sequence[Mapping[str, Any]],
    world: str,
    learners: Sequence[str],
    reference: str,
) -> list[str]:
    """The report's lines for ``world``: each learner's loss from the first setting, and the
    pairs the headline leaves out (``report.md``)."""
    label = {c["cell"]: cell_label(c) for c in cells if c["world"] == world}
    lost = losses(cells, curves, world, learners)
    out: list[str] = []
    if lost:
        first = next(c for c in cells if c["world"] == world)
        out += [
            f"### How much each learner loses from `{cell_label(first)}`",
            "",
            "Its final greedy policy's value in each setting minus in the first, paired over "
            "the learning households (negative: it lost; 95 % bootstrap CIs), beside the "
            "oracle's own change.",
            "",
            md_table(
                ["perception", "oracle", *learners],
                [
                    [
                        label[r["cell"]],
                        num(r["oracle"]),
                        *[f"{num(r[lid]['mean'])} {ci(r[lid]['ci'])}".strip() for lid in learners],
                    ]
                    for r in lost
                ],
            ),
            "",
        ]
    both = pairs(cells, curves, world, learners, reference)
    if both:
        out += [
            "### The other pairs (first − second, final regret; negative: the first ends closer)",
            "",
            md_table(
                ["perception", "pair", "Δ final regret"],
                [
                    [label[p["cell"]], f"{p['a']} − {p['b']}", f"{num(p['mean'])} {ci(p['ci'])}"]
                    for p in both
                ],
            ),
            "",
        ]
    return out
