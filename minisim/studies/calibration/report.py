"""What a calibration writes besides ``calibration.json``: the calibrated scenario (TOML), the
report (Markdown) and the plots of the loss over the parameters and of the Pareto front.

The loss plots show every evaluated point (the Sobol design fills the box, Nelder–Mead adds
points near the optimum): 1-D projections of the loss on each parameter and, for each pair of
parameters, the points coloured by loss over a triangulated contour. The Pareto plot puts the
first two targets' means against each other with their bands shaded.
"""

from __future__ import annotations

import contextlib
import itertools
import math
import os
import textwrap
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from minisim.runner.outputs import CALIBRATED_MARK
from minisim.studies.calibration.file import Calibration


def _value_text(p: Any, x: float) -> str:
    return f'"{int(x)}ms"' if p.duration else f"{x:g}"


def _toml_value(value: object) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, int | float):
        return repr(value)
    return '"' + str(value).replace("\\", "\\\\").replace('"', '\\"') + '"'


def scenario_text(cal: Calibration, found: Mapping[str, Any], path: Path) -> str:
    """The calibrated scenario: the base scenario extended with [set] and the fitted values,
    with a header saying what was fitted on what and the command that reproduces it."""
    best = found["best"]
    point = found["points"][best["index"]]
    base = os.path.relpath(cal.scenario_path.resolve(), path.parent.resolve())
    source = os.path.relpath(Path(cal.source).resolve(), Path.cwd())
    targets = ", ".join(
        f"{t} ({'priority, ' if t in cal.priority else ''}band {_band(cal.bands[t])})"
        for t in cal.targets
    )
    header = [
        f"The scenario {cal.base.name!r} with its open parameters fitted (docs/model.md §13).",
        f"Fitted on: {targets}.",
        f"Held out for validation: {', '.join(cal.held_out) or 'none'}.",
        f"Search: {len(found['points'])} points x {len(cal.seeds)} households (seeds "
        f"{cal.seeds[0]}..{cal.seeds[-1]}, common random numbers); validated on "
        f"{len(cal.validation_seeds)} fresh households (seeds {cal.validation_seeds[0]}.."
        f"{cal.validation_seeds[-1]}).",
        f"Chosen: {best['reason']}; loss {point['loss']:.4g}.",
    ]
    lines = [f"{CALIBRATED_MARK} from {source}: do not edit by hand, run it again.", "#"]
    for text in header:
        lines += [f"# {part}" for part in textwrap.wrap(text, 96)]
    for t in cal.targets:
        r = point["targets"][t]
        lines.append(
            f"#   {t}: search mean {_num(r['mean'])} (gap {r['gap']:.3g}, "
            f"{'met' if r['met'] else 'not met'})"
        )
    for row in found.get("validation", []):
        f = row["fitted"]
        lines.append(
            f"#   validation {row['id']} ({row['role']}): {_num(f['ours_mean'])}, holds "
            f"{'-' if f['holds'] is None else 'yes' if f['holds'] else 'no'}"
        )
    # A file named for what it holds (lockdown-house-fig8.toml) names the scenario so; the
    # default output (OUT/calibrated.toml) keeps the base's name with "-calibrated".
    default = path.name == "calibrated.toml"
    name = f"{cal.base.name}-calibrated" if default else path.stem
    reproduce = f"minisim calibrate {source}"
    if not default:
        reproduce += f" --scenario-out {os.path.relpath(path.resolve(), Path.cwd())}"
    lines += [
        f"# Reproduce: {reproduce}",
        "",
        f"name = {_toml_value(name)}",
        f"extends = {_toml_value(base)}",
        "",
    ]
    for key, value in cal.fixed.items():
        lines.append(_assignment(key, value))
    for p in cal.parameters:
        lines.append(f"{_key(p.key)} = {_value_text(p, best['values'][p.key])}")
    return "\n".join(lines) + "\n"


def _key(dotted: str) -> str:
    return ".".join(
        part if part.replace("_", "").isalnum() else _toml_value(part) for part in dotted.split(".")
    )


def _assignment(key: str, value: object) -> str:
    if "[" in key:
        return f"# not expressible as a TOML key here, apply with --set: {key} = {value!r}"
    return f"{_key(key)} = {_toml_value(value)}"


def _band(b: tuple[float, float] | list[float]) -> str:
    low, high = b
    if math.isinf(low):
        return f"< {high:g}"
    if math.isinf(high):
        return f"> {low:g}"
    return f"{low:g}-{high:g}"


def _cell(text: str) -> str:
    """Text for a Markdown table cell (a state label's "|" would split the cell)."""
    return text.replace("|", "\\|")


def _num(x: float | None) -> str:
    return "–" if x is None else f"{x:.3g}"


def _holds(h: bool | None) -> str:
    return "–" if h is None else "yes" if h else "**no**"


def markdown(cal: Calibration, found: Mapping[str, Any]) -> str:
    """``report.md``: the fit, how it was found, the trade-off, the validation."""
    best = found["best"]
    point = found["points"][best["index"]]
    lines = [
        f"# Calibration {cal.name}",
        "",
        cal.description.strip(),
        "",
        f"Base scenario `{os.path.normpath(cal.scenario_path)}`; fixed overrides: "
        + (", ".join(f"`{k} = {v}`" for k, v in cal.fixed.items()) or "none")
        + ".",
        "",
        "## The fit",
        "",
        "| parameter | range | fitted |",
        "|---|---|---|",
    ]
    for p in cal.parameters:
        scale = " (log scale)" if p.log else ""
        lines.append(
            f"| `{p.key}` | {p.text(p.low)} – {p.text(p.high)}{scale} | "
            f"**{p.text(best['values'][p.key])}** |"
        )
    lines += [
        "",
        f"Chosen: {best['reason']}.",
        "",
        f"**Loss**: {found['loss']}. **Search objective**: {found['objective']}.",
        "",
        "*gap*: how far the mean lies outside the band, relative to the band's largest finite "
        "end (0: inside); *met*: the whole 95 % CI lies in the band.",
        "",
        "| target | band | weight | priority | search mean [95 % CI] | gap | met |",
        "|---|---|---|---|---|---|---|",
    ]
    for t in cal.targets:
        r = point["targets"][t]
        low, high = r["ci"]
        ci = "" if low is None else f" [{low:.3g}, {high:.3g}]"
        lines.append(
            f"| {t} | {_band(cal.bands[t])} | {cal.weights[t]:g} | "
            f"{'yes' if t in cal.priority else 'no'} | {_num(r['mean'])}{ci} | {r['gap']:.3g} | "
            f"{'yes' if r['met'] else 'no'} |"
        )
    refinement = found["refinement"]
    lines += [
        "",
        "## How it was found",
        "",
        f"{cal.initial} points of a scrambled Sobol design (design seed {cal.design_seed}), then "
        + (
            f"Optuna's TPE, {refinement['rounds']} round(s) of up to {refinement['batch']} "
            f"points ({refinement['message']})"
            if refinement.get("method") == "tpe"
            else f"Nelder–Mead from point {refinement['from']} ({refinement['calls']} calls: "
            f"{refinement['message']})"
            if refinement.get("ran")
            else f"no refinement ({refinement['reason']})"
        )
        + f"; {len(found['points'])} distinct points, each on the same {len(cal.seeds)} "
        f"households (seeds {cal.seeds[0]}..{cal.seeds[-1]}). Every point is in "
        "`calibration.json`; `loss.png` shows the loss over the parameters.",
        "",
        "## The trade-off between the targets (Pareto front)",
        "",
        "The points no other point beats on every target's gap (`pareto.png`):",
        "",
        "| point | "
        + " | ".join(f"`{p.key}`" for p in cal.parameters)
        + " | "
        + " | ".join(cal.targets)
        + " | loss |",
        "|---" * (len(cal.parameters) + len(cal.targets) + 2) + "|",
    ]
    by_index = {p["index"]: p for p in found["points"]}
    for i in sorted(found["pareto"], key=lambda i: by_index[i]["loss"]):
        p = by_index[i]
        mark = " (chosen)" if i == best["index"] else ""
        lines.append(
            f"| {i}{mark} | "
            + " | ".join(q.text(p["values"][q.key]) for q in cal.parameters)
            + " | "
            + " | ".join(_num(p["targets"][t]["mean"]) for t in cal.targets)
            + f" | {p['loss']:.3g} |"
        )
    lines += _frontier_lines(cal, found)
    validation = found.get("validation", [])
    if validation:
        n = len(cal.validation_seeds)
        lines += [
            "",
            f"## Validation on {n} fresh households",
            "",
            f"Seeds {cal.validation_seeds[0]}..{cal.validation_seeds[-1]}, never seen by the "
            "search. *fitted*: the chosen point; *base*: the base scenario with no parameter "
            "changed (docs/model.md's literal reading when the base is the lockdown house). "
            "A target holds when its 95 % CI lies in its band; every other claim by the "
            "reproduction's own rule.",
            "",
            "| claim | role | paper | fitted [95 % CI] | holds | base | holds |",
            "|---|---|---|---|---|---|---|",
        ]
        for row in validation:
            f, b = row["fitted"], row["base"]
            low, high = f["ours_ci"]
            ci = "" if low is None else f" [{low:.3g}, {high:.3g}]"
            lines.append(
                f"| {_cell(row['claim'])} (`{row['id']}`) | {row['role']} | {row['paper']} | "
                f"{_num(f['ours_mean'])}{ci} | {_holds(f['holds'])} | {_num(b['ours_mean'])} | "
                f"{_holds(b['holds'])} |"
            )
        held = [r for r in validation if r["role"] == "held out"]
        ok = sum(bool(r["fitted"]["holds"]) for r in held)
        base_ok = sum(bool(r["base"]["holds"]) for r in held)
        lines += [
            "",
            f"Held-out claims that hold: **{ok} of {len(held)}** fitted, {base_ok} of "
            f"{len(held)} under the base scenario.",
        ]
    return "\n".join(lines) + "\n"


def _frontier_lines(cal: Calibration, found: Mapping[str, Any]) -> list[str]:
    """The measured frontier between the two targets (fit.frontier), as a table and a sentence."""
    trade = found.get("frontier")
    if not trade:
        return []
    x, y = trade["x"], trade["y"]
    lines = [
        "",
        f"## The frontier: {y} at each level of {x}",
        "",
        f"{x}'s band ({_band(cal.bands[x])}) cut into levels; for each, the evaluated point with "
        f"its {x} mean in the level whose {y} mean comes closest to {_band(cal.bands[y])} "
        "(means and 95 % CIs over the search households; `pareto.png` draws every point):",
        "",
        f"| {x} level | points | best point | {x} [95 % CI] | {y} [95 % CI] | "
        + " | ".join(f"`{p.key}`" for p in cal.parameters)
        + " |",
        "|---" * (5 + len(cal.parameters)) + "|",
    ]
    for level in trade["levels"]:
        span = f"{level['x_from']:.4g}–{level['x_to']:.4g}"
        b = level["best"]
        if b is None:
            lines.append(f"| {span} | 0 | – | – | – |" + " – |" * len(cal.parameters))
            continue

        def shown(t: str, b: Mapping[str, Any] = b) -> str:
            low, high = b[t]["ci"]
            ci = "" if low is None else f" [{low:.3g}, {high:.3g}]"
            return f"{_num(b[t]['mean'])}{ci}"

        lines.append(
            f"| {span} | {level['points']} | {b['index']} | {shown(x)} | {shown(y)} | "
            + " | ".join(p.text(b["values"][p.key]) for p in cal.parameters)
            + " |"
        )
    c = trade["closest"]
    lines.append("")
    same = [p["targets"][x]["mean"] == p["targets"][y]["mean"] for p in found["points"]]
    if same and all(same):
        lines += [
            f"**{x} and {y} have the same mean at every point**: they measure the same time "
            "(a run no longer than their windows, `metrics.window`), so this frontier says "
            "nothing.",
            "",
        ]
    if trade["in_box"]:
        lines.append(
            f"**{len(trade['in_box'])} points have both means in their bands** (points "
            + ", ".join(map(str, trade["in_box"][:10]))
            + f"); {len(trade['meets_both'])} meet both with their whole CIs."
        )
    else:
        lines.append(
            f"**The frontier never enters the box** ({x} {_band(cal.bands[x])} and {y} "
            f"{_band(cal.bands[y])}) in {len(found['points'])} points: the closest of them all "
            "(by the larger of its two relative gaps) is point "
            f"{c['index']}, {x} {_num(c[x])} and {y} {_num(c[y])} ("
            + ", ".join(f"`{p.key}` = {p.text(c['values'][p.key])}" for p in cal.parameters)
            + ")."
        )
    lines += _first_window_lines(
        found,
        [("closest", c["index"])]
        + [
            (f"{lv['x_from']:.4g}–{lv['x_to']:.4g}", lv["best"]["index"])
            for lv in trade["levels"]
            if lv["best"]
        ],
    )
    return lines


def _first_window_lines(found: Mapping[str, Any], rows: list[tuple[str, int]]) -> list[str]:
    """What the robot did in the first window at some points: its behaviour mix and
    failures (fit.first_window), the why of the naive band."""
    by_index = {p["index"]: p for p in found["points"]}
    shown = [(label, by_index[i]) for label, i in rows if by_index[i].get("first_window")]
    if not shown:
        return []
    names = list(shown[0][1]["first_window"]["shares"])
    lines = [
        "",
        "What the robot does in the first window at those points (mean over the search "
        "households): each behaviour's share of the time (a failed one's time included) and "
        "failures per hour:",
        "",
        "| point | " + " | ".join(names) + " | failures / h |",
        "|---" * (len(names) + 2) + "|",
    ]
    for label, p in shown:
        w = p["first_window"]
        lines.append(
            f"| {p['index']} ({label}) | "
            + " | ".join(f"{w['shares'][b]:.2f}" for b in names)
            + f" | {w['failures_per_hour']:.1f} |"
        )
    return lines


def _save(fig: Any, path: Path) -> None:
    """Save atomically (a temporary file, then a rename)."""
    tmp = path.with_name(path.name + ".tmp.png")
    try:
        fig.savefig(tmp, dpi=110)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def draw(cal: Calibration, found: Mapping[str, Any], loss_png: Path, pareto_png: Path) -> None:
    """``loss.png`` (1-D projections and 2-D maps of the loss) and ``pareto.png``."""
    import numpy as np
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    points = found["points"]
    best = found["best"]["index"]
    params = cal.parameters
    pairs = list(itertools.combinations(range(len(params)), 2))
    ncols = len(params) + len(pairs)
    fig = Figure(figsize=(4.2 * ncols, 3.8), layout="constrained")
    FigureCanvasAgg(fig)
    loss = np.array([p["loss"] for p in points])
    shown = np.log10(loss + 1e-4)
    xs = {p.key: np.array([q["values"][p.key] for q in points]) for p in params}

    def axis_values(p: Any) -> np.ndarray:
        return xs[p.key] / 1000 if p.duration else xs[p.key]

    def label(p: Any) -> str:
        return f"{p.key} [s]" if p.duration else p.key

    for i, p in enumerate(params):
        ax = fig.add_subplot(1, ncols, i + 1)
        x = axis_values(p)
        ax.scatter(x, loss, s=14, c="tab:blue", alpha=0.7, label="evaluated points")
        ax.scatter([x[best]], [loss[best]], s=90, marker="*", c="tab:red", label="chosen")
        ax.set_xlabel(label(p))
        ax.set_ylabel("loss")
        ax.set_yscale("symlog", linthresh=1e-3)
        if p.log:
            ax.set_xscale("log")
        ax.set_title(f"loss over {p.key}", fontsize="medium")
        ax.grid(alpha=0.3)
        ax.legend(fontsize="small")
    for j, (a, b) in enumerate(pairs):
        ax = fig.add_subplot(1, ncols, len(params) + j + 1)
        pa, pb = params[a], params[b]
        x, y = axis_values(pa), axis_values(pb)
        if len(points) >= 4 and np.ptp(x) > 0 and np.ptp(y) > 0:
            with contextlib.suppress(Exception):  # degenerate triangulations (collinear points)
                ax.tricontourf(x, y, shown, levels=12, cmap="viridis_r", alpha=0.6)
        sc = ax.scatter(x, y, c=shown, s=18, cmap="viridis_r", edgecolors="k", linewidths=0.3)
        ax.scatter([x[best]], [y[best]], s=140, marker="*", c="tab:red")
        fig.colorbar(sc, ax=ax, label="log10(loss + 1e-4)")
        ax.set_xlabel(label(pa))
        ax.set_ylabel(label(pb))
        ax.set_title(f"loss over ({pa.key}, {pb.key})", fontsize="medium")
    fig.suptitle(
        f"{cal.name}: loss of each evaluated point ({len(cal.seeds)} households each)",
        fontsize="medium",
    )
    _save(fig, loss_png)

    fig = Figure(figsize=(6.5, 5), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(1, 1, 1)
    targets = cal.targets
    front = set(found["pareto"])
    if len(targets) >= 2:
        t1, t2 = targets[:2]
        m1 = np.array([_nan(p["targets"][t1]["mean"]) for p in points])
        m2 = np.array([_nan(p["targets"][t2]["mean"]) for p in points])
        inside = [i for i in range(len(points)) if i in front]
        ax.scatter(m1, m2, s=14, c="tab:grey", alpha=0.6, label="evaluated points")
        order = sorted(inside, key=lambda i: m1[i])
        ax.plot(m1[order], m2[order], "-o", c="tab:orange", ms=5, label="Pareto front")
        trade = found.get("frontier")
        if trade and {trade["x"], trade["y"]} == {t1, t2}:
            chosen = [lv["best"]["index"] for lv in trade["levels"] if lv["best"]]
            ax.plot(
                m1[chosen],
                m2[chosen],
                "s--",
                c="tab:blue",
                ms=6,
                mfc="none",
                label=f"frontier: best {trade['y']} per {trade['x']} level",
            )
        ax.scatter([m1[best]], [m2[best]], s=140, marker="*", c="tab:red", label="chosen")
        for t, span in ((t1, ax.axvspan), (t2, ax.axhspan)):
            low, high = cal.bands[t]
            lo = low if math.isfinite(low) else -1e9
            hi = high if math.isfinite(high) else 1e9
            span(lo, hi, color="tab:green", alpha=0.08)
        ax.set_xlim(np.nanmin(m1) - 5, np.nanmax(m1) + 5)
        ax.set_ylim(np.nanmin(m2) - 5, np.nanmax(m2) + 5)
        ax.set_xlabel(f"{t1} (band {_band(cal.bands[t1])}, shaded)")
        ax.set_ylabel(f"{t2} (band {_band(cal.bands[t2])}, shaded)")
        ax.set_title("The targets against each other: where both bands meet, both hold")
    else:
        (t1,) = targets
        m1 = np.array([_nan(p["targets"][t1]["mean"]) for p in points])
        ax.scatter(range(len(points)), m1, s=14, label="evaluated points (in order)")
        ax.scatter([best], [m1[best]], s=140, marker="*", c="tab:red", label="chosen")
        low, high = cal.bands[t1]
        ax.axhspan(
            low if math.isfinite(low) else np.nanmin(m1) - 5,
            high if math.isfinite(high) else np.nanmax(m1) + 5,
            color="tab:green",
            alpha=0.1,
        )
        ax.set_xlabel("point")
        ax.set_ylabel(t1)
        ax.set_title("One target: the front is the best point")
    ax.grid(alpha=0.3)
    ax.legend(fontsize="small")
    _save(fig, pareto_png)


def _nan(x: float | None) -> float:
    return float("nan") if x is None else x
