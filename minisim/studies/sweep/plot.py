"""Robustness curves of a sweep: policy agreement, late wellbeing and the judged value of each
learner's greedy policy against each swept parameter, one line per learner, with 95 %
confidence intervals over the seeds.

Each point is a mean over seeds. Where other parameters are swept too, a seed's value at a point
is first averaged over the cells that share the point's value (the other parameters' values
weighted equally), then the CI is taken over the seeds: the seed, one household and its
perception noise in every cell, is the unit of replication. Runs that failed are left out (the
tables count them).

Late wellbeing is the mean wellbeing over the last ``[metrics] window`` of the run: each learner's
own robot in ``twins`` mode; in ``shared`` mode one robot, whose actions the acting learner
chose, so one line named after it.

The greedy value is a row's ``greedy_value`` mean: the learner's greedy policy evaluated after
the run on held-out households (:func:`minisim.runner.policy_value.judge`), a value (time-weighted
mean
wellbeing after the warm-up) comparable across cells. Regret (oracle − greedy) and oracle
agreement are drawn only when the rows carry them (runs given an oracle); a sweep computes no
oracle per cell (scenarios/sweeps/README.md says why).
"""

from __future__ import annotations

import math
import re
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs
from rich.table import Table

from minisim.measure.metrics import mean_ci
from minisim.runner import outputs
from minisim.studies.sweep.file import Axis, Sweep, swept
from minisim.units import format_duration

METRICS = {
    "agreement": "policy agreement (of 16)",
    "late_wellbeing": "late wellbeing",
    "greedy_value": "greedy value",
    "regret": "regret",
    "oracle_agreement": "oracle agreement (of 16)",
}

#: The metrics every sweep's tables and plots show; the others only when the rows carry them.
ALWAYS = ("agreement", "late_wellbeing", "greedy_value")


@attrs.frozen
class Point:
    mean: float | None
    low: float | None
    high: float | None
    n: int


@attrs.frozen
class AxisCurves:
    """One swept parameter: per metric and series (learner), a point per value."""

    axis: Axis
    curves: Mapping[tuple[str, str], tuple[Point, ...]]
    ok: tuple[int, ...]
    failed: tuple[int, ...]


def _values(row: Mapping[str, Any]) -> dict[tuple[str, str], float | None]:
    out: dict[tuple[str, str], float | None] = {}
    for lid, entry in row["learners"].items():
        out["agreement", lid] = entry["policy_agreement"]
    for lid, entry in row["learners"].items():
        if "wellbeing" in entry:
            out["late_wellbeing", lid] = entry["wellbeing"]["last"]
    if row["mode"] == "shared":
        out["late_wellbeing", f"robot ({row['acting']} acting)"] = row["wellbeing"]["last"]
    for metric in ("greedy_value", "regret"):
        for lid, entry in row["learners"].items():
            if isinstance(entry.get(metric), Mapping):
                out[metric, lid] = entry[metric]["mean"]
    for lid, entry in row["learners"].items():
        if entry.get("oracle_agreement") is not None:
            out["oracle_agreement", lid] = entry["oracle_agreement"]
    return out


def shown(curves: Sequence[AxisCurves]) -> list[str]:
    """The metrics the tables and plots show: :data:`ALWAYS`, then regret and oracle
    agreement when any row carries them."""
    have = {m for ac in curves for m, _ in ac.curves}
    return [m for m in METRICS if m in ALWAYS or m in have]


def _plotted(sweep: Sweep) -> list[Axis]:
    """The axes a sweep's figures are drawn against (none swept: one pseudo-axis, all runs)."""
    return list(swept(sweep)) or [Axis("all runs", (0,), ("",))]


def planned_outputs(sweep: Sweep, out: Path) -> list[Path]:
    """Every file :func:`plot` writes into ``out``, known before the runs (so that a file of
    the user's there is refused first): ``robustness.json`` and a PNG per plotted axis."""
    return [
        out / "robustness.json",
        *(out / f"robustness-{_slug(a.path)}.png" for a in _plotted(sweep)),
    ]


def robustness(sweep: Sweep, rows: Sequence[Mapping[str, Any]]) -> list[AxisCurves]:
    """The curves of every swept parameter (an empty grid gives one pseudo-axis, all runs)."""
    by_key = {}
    for row in rows:
        by_key.setdefault(row["run"], row)  # a duplicate (never written by a sweep) counts once
    runs = [(spec, by_key.get(spec.key)) for spec in sweep.runs()]
    axes = [(sweep.axes.index(a) if a in sweep.axes else None, a) for a in _plotted(sweep)]
    out = []
    for position, axis in axes:
        # value index -> seed index -> (metric, series) -> values over the cells
        acc: dict[int, dict[int, dict[tuple[str, str], list[float]]]] = defaultdict(
            lambda: defaultdict(lambda: defaultdict(list))
        )
        order: dict[tuple[str, str], None] = {}
        ok = [0] * len(axis.values)
        failed = [0] * len(axis.values)
        for spec, row in runs:
            if row is None:
                continue
            j = 0 if position is None else spec.cell.at[position]
            if row["status"] != "ok":
                failed[j] += 1
                continue
            ok[j] += 1
            for name, value in _values(row).items():
                order.setdefault(name)
                if value is not None:
                    acc[j][spec.seed_index][name].append(value)
        curves = {}
        for name in order:
            points = []
            for j in range(len(axis.values)):
                per_seed = [sum(v) / len(v) for s in acc[j].values() if (v := s.get(name))]
                mean, (low, high) = mean_ci(per_seed)
                points.append(Point(mean, low, high, len(per_seed)))
            curves[name] = tuple(points)
        out.append(AxisCurves(axis, curves, tuple(ok), tuple(failed)))
    return out


def _window(sweep: Sweep) -> str:
    window = sweep.cells[0].scenario.metrics.window_ms if sweep.cells else 0
    return format_duration(window) if window else "window"


def _fmt(point: Point) -> str:
    if point.mean is None:
        return "–"
    if point.low is None:
        return f"{point.mean:.2f}"
    return f"{point.mean:.2f} [{point.low:.2f}, {point.high:.2f}]"


#: Below this many seeds per point the table says how wide its CIs are.
FEW_SEEDS = 5


def tables(sweep: Sweep, curves: Sequence[AxisCurves]) -> list[Table]:
    """The curves as rich tables: one per swept parameter, a row per value and learner."""
    out = []
    metrics = shown(curves)
    for ac in curves:
        caption = (
            f"late wellbeing: mean over the last {_window(sweep)}; greedy value: the greedy "
            "policy's value on held-out households; other swept parameters averaged"
        )
        few = min((p.n for points in ac.curves.values() for p in points if p.n), default=0)
        if 0 < few < FEW_SEEDS:
            caption += (
                f"; from {few} seeds a 95 % CI (Student's t, {few - 1} degree"
                f"{'' if few == 2 else 's'} of freedom) is wide and may pass the figure's "
                "possible range"
            )
        table = Table(title=f"{sweep.name}: {ac.axis.path} — mean [95 % CI] over seeds")
        table.caption = caption
        for col in ("value", "runs", "learner", *(METRICS[m] for m in metrics)):
            table.add_column(col, justify="left" if col in ("value", "learner") else "right")
        series = list(dict.fromkeys(s for _, s in ac.curves))
        for j, value_label in enumerate(ac.axis.labels):
            runs = f"{ac.ok[j]}" + (f" ([red]{ac.failed[j]} failed[/])" if ac.failed[j] else "")
            for k, name in enumerate(series):
                cells = []
                for metric in metrics:
                    points = ac.curves.get((metric, name))
                    cells.append(_fmt(points[j]) if points else "")
                table.add_row(
                    value_label if k == 0 else "",
                    runs if k == 0 else "",
                    name,
                    *cells,
                    end_section=k == len(series) - 1,
                )
        out.append(table)
    return out


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_]+", "-", text).strip("-") or "all"


def _nan(x: float | None) -> float:
    return math.nan if x is None else x


#: What a panel's y label adds to the metric's name (``{}``: the late-wellbeing window).
_SUFFIX = {
    "late_wellbeing": ", last {}",
    "greedy_value": " (held-out households)",
    "regret": " (oracle − greedy)",
}


def plot(sweep: Sweep, curves: Sequence[AxisCurves], out: Path) -> list[Path]:
    """``out/robustness-<parameter>.png`` per swept parameter (and ``robustness.json``, the same
    numbers); returns the PNG paths. One panel per metric of :func:`shown`: policy agreement,
    late wellbeing and greedy value, then regret and oracle agreement when the rows carry them.
    Needs no display (matplotlib's Agg canvas)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    out.mkdir(parents=True, exist_ok=True)
    made = []
    data = []
    metrics = shown(curves)
    columns = 3 if len(metrics) > 4 else 2 if len(metrics) == 4 else len(metrics)
    rows = -(-len(metrics) // columns)
    for ac in curves:
        axis = ac.axis
        numeric = axis.numeric and axis.path != "all runs"
        xs = list(axis.values) if numeric else list(range(len(axis.values)))
        fig = Figure(figsize=(5.2 * columns, 4.2 * rows), layout="constrained")
        FigureCanvasAgg(fig)
        grid = fig.subplots(rows, columns, squeeze=False).ravel()
        for ax in grid[len(metrics) :]:
            ax.set_visible(False)
        span = (max(xs) - min(xs)) if len(xs) > 1 else 1
        for ax, metric in zip(grid, metrics, strict=False):
            names = [name for m, name in ac.curves if m == metric]
            for k, name in enumerate(names):
                points = ac.curves[metric, name]
                # Dodge the lines a little so that overlapping CIs stay readable.
                shift = (k - (len(names) - 1) / 2) * 0.012 * span
                means = [_nan(p.mean) for p in points]
                low = [_nan(p.mean) - _nan(p.low) if p.low is not None else 0 for p in points]
                high = [_nan(p.high) - _nan(p.mean) if p.high is not None else 0 for p in points]
                ax.errorbar(
                    [x + shift for x in xs],
                    means,
                    yerr=[low, high],
                    marker="o",
                    capsize=3,
                    label=name,
                )
            ax.set_xlabel(axis.path)
            ax.set_ylabel(METRICS[metric] + _SUFFIX.get(metric, "").format(_window(sweep)))
            if not numeric:
                ax.set_xticks(xs, list(axis.labels), rotation=15)
            if metric in ("agreement", "oracle_agreement"):
                ax.set_ylim(-0.5, 16.5)
            if metric == "regret":
                ax.axhline(0, color="grey", lw=0.8)
            ax.grid(alpha=0.3)
            if names:
                ax.legend(fontsize="small")
            else:
                ax.text(0.5, 0.5, "not in the rows", ha="center", transform=ax.transAxes)
        n = max((p.n for points in ac.curves.values() for p in points), default=0)
        fig.suptitle(
            f"{sweep.name}: {axis.path} (mean of {n} seeds, 95 % CI; other swept parameters "
            "averaged)",
            fontsize="medium",
        )
        path = out / f"robustness-{_slug(axis.path)}.png"
        outputs.write_figure(fig, path, dpi=110)
        made.append(path)
        data.append(
            {
                "parameter": axis.path,
                "values": list(axis.values),
                "labels": list(axis.labels),
                "runs_ok": list(ac.ok),
                "runs_failed": list(ac.failed),
                "curves": [
                    {"metric": m, "series": s, "points": [attrs.asdict(p) for p in points]}
                    for (m, s), points in ac.curves.items()
                ],
            }
        )
    outputs.write_json(out / "robustness.json", data)
    return made
