"""``minisim plot``: one PNG of a whole run, from its summary or its trace, no viewer needed.

The figure a researcher pastes into a lab notebook: wellbeing over the run (one panel per robot,
side by side on the same axes in twins mode), the share of each hour spent in each behaviour,
the temperature the real steps were chosen at, failures per hour, and every learner's greedy
policy beside the paper's Fig. 7.

:func:`load` (from :mod:`minisim.report.run_picture`, which reads and checks the sources) reads
a summary or a trace into a :class:`Picture` (or raises :class:`PlotError`, a located message);
this module draws it: :func:`figure` returns the Figure (the tests read its axes), :func:`save`
writes the PNG atomically, marked as minisim's so the output policy recognises it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from minisim import __version__
from minisim.model.spaces import BEHAVIOURS, SHORT_NAMES, STATE_LABELS
from minisim.report.run_picture import (
    TIE,
    Picture,
    PlotError,
    from_summary,
    from_trace,
    load,
)
from minisim.report.style import COLOURS
from minisim.runner import outputs
from minisim.units import format_duration

if TYPE_CHECKING:  # matplotlib is imported when drawing: a refused input does not wait for it
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

# The reading's names are served from here too: ``minisim plot`` and the tests ask this module.
__all__ = [
    "TITLE_BEHAVIOURS",
    "TITLE_FAILURES",
    "TITLE_POLICY",
    "TITLE_TEMPERATURE",
    "TITLE_WELLBEING",
    "Picture",
    "PlotError",
    "figure",
    "from_summary",
    "from_trace",
    "load",
    "save",
]

TITLE_WELLBEING = "wellbeing"
TITLE_BEHAVIOURS = "behaviour shares per hour"
TITLE_TEMPERATURE = "temperature of the real steps (mean per hour)"
TITLE_FAILURES = "failures per hour"
TITLE_POLICY = "greedy policy per state vs the paper's Fig. 7"


def _time_axis(end_s: float) -> tuple[float, str]:
    """Seconds per x unit and its label: hours for runs of up to two days, else days."""
    return (3600.0, "hours") if end_s <= 2 * 86400 else (86400.0, "days")


def _edges(h: Mapping[str, Any], end_s: float, unit_s: float) -> np.ndarray:
    """The hours' edges in x units, the last one at the run's end (a last hour may be short):
    every series is drawn as steps over its hours, so even a single hour shows."""
    n = len(h["wellbeing"]["mean"])
    return np.minimum(np.arange(n + 1) * h["bin_seconds"], max(end_s, 1e-9)) / unit_s


def _floats(values: Iterable[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _robot_label(picture: Picture, robot: str) -> str:
    if picture.mode == "twins":
        return f"{robot}'s robot"
    return f"the robot ({picture.acting} acting)" if picture.acting else "the robot"


def _draw_wellbeing(ax: Axes, h: Mapping[str, Any], edges: np.ndarray, colour: str) -> None:
    w = h["wellbeing"]
    ax.stairs(
        _floats(w["max"]),
        edges,
        baseline=_floats(w["min"]),
        fill=True,
        color=colour,
        alpha=0.2,
        lw=0,
        label="min-max in the hour",
    )
    ax.stairs(
        _floats(w["mean"]), edges, baseline=None, color=colour, lw=1.5, label="mean in the hour"
    )
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)


#: How a damaged chunk's span, not read, is shown on every time axis.
GAP_LABEL = "damaged chunk (not read)"


def _chunks(n: int) -> str:
    return f"{n} chunk" if n == 1 else f"{n} chunks"


def _shade_gaps(ax: Axes, picture: Picture, unit_s: float) -> None:
    """Hatch the spans of the trace's damaged chunks: what is drawn there is not the run's."""
    for k, (start_s, end_s) in enumerate(picture.gaps):
        ax.axvspan(
            start_s / unit_s,
            max(end_s, start_s + 1) / unit_s,
            facecolor="#ffffff",
            edgecolor="#888888",
            hatch="///",
            alpha=0.9,
            lw=0,
            zorder=3,
            label=GAP_LABEL if k == 0 else None,
        )


BEHAVIOUR_COLOURS = [
    "#4c72b0",
    "#8c8c8c",
    "#dd8452",
    "#c44e52",
    "#937860",
    "#55a868",
    "#8172b3",
    "#da8bc3",
]


def _draw_shares(ax: Axes, h: Mapping[str, Any], edges: np.ndarray) -> None:
    """The hours' shares stacked in behaviour order, idle time on top."""
    shares = np.array([h["behaviours"][b] for b in BEHAVIOURS], dtype=float)
    idle = np.clip(1 - shares.sum(axis=0), 0, 1)
    bottom = np.zeros(shares.shape[1])
    layers = [*zip(BEHAVIOURS, shares, BEHAVIOUR_COLOURS, strict=True)]
    for label, share, colour in [*layers, ("idle (no behaviour)", idle, "#eeeeee")]:
        top = bottom + share
        ax.stairs(top, edges, baseline=bottom, fill=True, color=colour, lw=0, label=label)
        bottom = top
    ax.set_ylim(0, 1)


def _draw_policy(ax: Axes, picture: Picture) -> None:
    learners = list(picture.policies)
    ax.set_axis_off()
    ax.set_title(TITLE_POLICY, fontsize=10)
    if not learners:
        ax.text(0.5, 0.5, "no Q table in the source", ha="center", va="center")
        return
    cells, colours = [], []
    for state in STATE_LABELS:
        paper = picture.paper[state]
        row, row_colours = [SHORT_NAMES.get(paper, paper)], ["#ffffff"]
        for lid in learners:
            action = picture.policies[lid][state]
            row.append(
                "tie"
                if action == TIE
                else "✓"
                if action == paper
                else SHORT_NAMES.get(action, action)
            )
            row_colours.append(
                "#ffeda0" if action == TIE else "#c7e9c0" if action == paper else "#fcbba1"
            )
        cells.append(row)
        colours.append(row_colours)
    agree = {
        lid: sum(picture.policies[lid][s] == picture.paper[s] for s in STATE_LABELS)
        for lid in learners
    }
    table = ax.table(
        cellText=cells,
        cellColours=colours,
        rowLabels=list(STATE_LABELS),
        colLabels=["Fig. 7", *(f"{lid}\n{agree[lid]}/16" for lid in learners)],
        loc="upper center",
        cellLoc="center",
        bbox=[0.32, 0.12, 0.68, 0.86],
    )
    table.auto_set_font_size(False)
    table.set_fontsize(7.5)
    import textwrap

    legend = ", ".join(f"{s} = {b}" for b, s in SHORT_NAMES.items())
    ax.text(
        0.0,
        0.06,
        # wrapped here: matplotlib's own wrap=True let the line run past the figure's edge
        "✓ (green): the paper's action; red: another; tie (yellow): no single best action.\n"
        + textwrap.fill(legend, 80),
        fontsize=7,
        va="top",
        transform=ax.transAxes,
    )


def figure(picture: Picture) -> Figure:
    """The whole-run figure of ``picture`` (not saved: :func:`save` writes it)."""
    from matplotlib.figure import Figure

    robots = list(picture.robots)
    n = len(robots)
    unit_s, unit = _time_axis(picture.end_s)
    fig = Figure(figsize=(4.6 * n + 6.4, 12.5), layout="constrained")
    grid = fig.add_gridspec(4, n + 1, width_ratios=[*([1.0] * n), 1.25 if n > 1 else 1.0])
    first_w = first_x = None
    wellbeing_axes: list[Axes] = []
    for i, robot in enumerate(robots):
        h = picture.robots[robot]
        x = _edges(h, picture.end_s, unit_s)
        colour = COLOURS.get(robot, "black") if picture.mode == "twins" else "black"
        ax = fig.add_subplot(grid[0, i], sharey=first_w, sharex=first_x)
        first_w = first_w or ax
        first_x = first_x or ax
        _draw_wellbeing(ax, h, x, colour)
        _shade_gaps(ax, picture, unit_s)
        ax.set_title(f"{TITLE_WELLBEING}: {_robot_label(picture, robot)}", fontsize=10)
        if i == 0:
            ax.set_ylabel("wellbeing (Eq. 10)")
            ax.legend(fontsize=7, loc="lower right")
        else:
            ax.tick_params(labelleft=False)
        wellbeing_axes.append(ax)
        bx = fig.add_subplot(grid[1, i], sharex=first_x)
        _draw_shares(bx, h, x)
        _shade_gaps(bx, picture, unit_s)
        bx.set_title(f"{TITLE_BEHAVIOURS}: {_robot_label(picture, robot)}", fontsize=10)
        if i == 0:
            bx.set_ylabel("share of the hour")
        else:
            bx.tick_params(labelleft=False)
        if i == n - 1:
            bx.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    tx = fig.add_subplot(grid[2, :n], sharex=first_x)
    drawn = 0
    for robot in robots:
        h = picture.robots[robot]
        x = _edges(h, picture.end_s, unit_s)
        # Learners with the same schedule see the same visits in shared mode, so their
        # temperatures are the same: one line, all of their names on it.
        same: dict[bytes, list[str]] = {}
        series = {}
        for lid, values in h["temperature"].items():
            y = _floats(values)
            if np.any(y > 0):
                same.setdefault(y.tobytes(), []).append(lid)
                series[lid] = y
        for lids in same.values():
            lids.sort(key=lambda lid: lid != picture.acting)  # the acting learner first
            lid, y = lids[0], series[lids[0]]
            acting = picture.mode == "shared" and lid == picture.acting
            label = " = ".join([f"{lid} (acting)" if acting else lid, *lids[1:]])
            tx.stairs(
                y,
                x,
                baseline=None,
                color=COLOURS.get(lid),
                lw=2.2 if acting else 1.2,
                label=label,
                ls="-" if acting or picture.mode == "twins" or not picture.acting else "--",
            )
            drawn += 1
    _shade_gaps(tx, picture, unit_s)
    tx.set_title(TITLE_TEMPERATURE, fontsize=10)
    tx.set_ylabel("Boltzmann T")
    if drawn:
        tx.set_yscale("log")
        tx.legend(fontsize=7, loc="upper right")
    else:
        tx.text(
            0.5,
            0.5,
            "no temperature (no Boltzmann learner, or no steps)",
            ha="center",
            va="center",
            transform=tx.transAxes,
        )
    tx.grid(alpha=0.3)
    fx = fig.add_subplot(grid[3, :n], sharex=first_x)
    for robot in robots:
        h = picture.robots[robot]
        colour = COLOURS.get(robot, "black") if picture.mode == "twins" else "#c44e52"
        fx.stairs(
            h["failures"],
            _edges(h, picture.end_s, unit_s),
            baseline=None,
            color=colour,
            label=_robot_label(picture, robot),
        )
    _shade_gaps(fx, picture, unit_s)
    fx.set_title(TITLE_FAILURES, fontsize=10)
    fx.set_ylabel("failed or lost (D-6)")
    fx.set_xlabel(f"{unit} since the start")
    fx.set_ylim(bottom=0)
    fx.set_xlim(0, picture.end_s / unit_s)
    fx.grid(alpha=0.3)
    if n > 1:
        fx.legend(fontsize=7, loc="upper right")
    _draw_policy(fig.add_subplot(grid[:, n]), picture)
    end = format_duration(round(picture.end_s * 1000))  # "4d 13h", not "4.54167 days"
    fig.suptitle(
        f"{picture.scenario}, seed {picture.seed}, {picture.mode} mode, {end}"
        + (" (interrupted)" if picture.interrupted else "")
        + (f" ({_chunks(len(picture.gaps))} damaged, not read)" if picture.gaps else "")
        + f"  —  from {picture.source}",
        fontsize=11,
    )
    return fig


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` atomically, tagged ``Software: minisim`` (how the
    output policy recognises a plot it may replace)."""
    outputs.write_figure(fig, path, dpi=100, metadata={"Software": f"minisim {__version__}"})
    return path
