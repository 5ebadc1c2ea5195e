"""A study's figures, from ``cells.json`` and ``curves.csv`` alone (so an existing folder can be
drawn again): final regret against each grid axis, the learning curves of every cell, and the
time to ε against each axis. Every title names the world, its overrides and the settings the
panel holds fixed.

Each point is a mean over the learning households with its 95 % CI band (Student t over the
seeds, the unit of replication); a time to ε that fewer than half the households reach is drawn
as an open marker at the run's end ("never", censored).
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from minisim import __version__
from minisim.measure.metrics import mean_ci
from minisim.report.style import colour
from minisim.runner import outputs
from minisim.studies.robustness.report import CELLS, CURVES, cell_label

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

FIGURES = "figures"


class PlotError(Exception):
    """A folder that holds no study's outputs (a usage error)."""


#: What a folder that is no study's is told (``minisim plot`` takes either kind of source).
NOT_A_STUDY = (
    "a folder, not a study's: minisim plot draws a run's summary (.summary.json) or trace "
    "(.mcap), or the folder of a finished study"
)


def is_study(folder: Path) -> bool:
    return (folder / "study.json").exists()


def load(folder: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """The cells and curve rows of a study folder, checked enough to draw."""
    try:
        cells = json.loads((folder / CELLS).read_text(encoding="utf-8"))
        with open(folder / CURVES, newline="", encoding="utf-8") as f:
            curves = list(csv.DictReader(f))
    except FileNotFoundError as err:
        if not is_study(folder):
            raise PlotError(f"{folder}: {NOT_A_STUDY}") from None
        raise PlotError(
            f"{folder}: no {Path(err.filename).name}: not a finished study's folder yet "
            "(rerun its minisim study command to finish it)"
        ) from None
    except (OSError, ValueError, csv.Error) as err:
        raise PlotError(f"{folder}: cannot read the study's outputs: {err}") from None
    if not isinstance(cells, list) or not all(
        isinstance(c, dict) and {"world", "cell", "settings", "learners"} <= c.keys() for c in cells
    ):
        raise PlotError(f"{folder / CELLS}: not a study's cells.json")
    return cells, curves


def _float(text: str | None) -> float | None:
    try:
        x = float(text) if text not in (None, "") else None
    except ValueError:
        return None
    return x if x is not None and math.isfinite(x) else None


def _title(cell: Mapping[str, Any], fixed: Sequence[str], worlds: Mapping[str, str]) -> str:
    """``world W · the settings held fixed``, and the world's overrides on a second line."""
    head = ", ".join(
        [f"world {cell['world']}"]
        + [f"{k.rpartition('.')[2]}={_v(cell['settings'][k])}" for k in fixed]
    )
    return head + (f"\nset: {worlds[cell['world']]}" if worlds.get(cell["world"]) else "")


def _short(key: str) -> str:
    """A key by its last two parts (``music.miss_rate``): enough to tell overrides apart."""
    return ".".join(key.split(".")[-2:])


def _columns(panels: int) -> int:
    return 2 if panels in (2, 4) else min(panels, 3)


def _v(x: object) -> str:
    return f"{x:g}" if isinstance(x, float) else str(x)


def _learners(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    return list(cells[0]["learners"]) if cells else []


def _axes_of(cells: Sequence[Mapping[str, Any]]) -> list[str]:
    return list(cells[0]["settings"]) if cells else []


def _groups(
    cells: Sequence[Mapping[str, Any]], axis: str
) -> dict[tuple[str, tuple[tuple[str, str], ...]], list[Mapping[str, Any]]]:
    """Cells by (world, the other axes' values), each group ordered along ``axis``."""
    out: dict[Any, list[Mapping[str, Any]]] = defaultdict(list)
    for c in cells:
        rest = tuple((k, _v(v)) for k, v in c["settings"].items() if k != axis)
        out[c["world"], rest].append(c)
    return dict(out)


def _per_seed(curves: Sequence[Mapping[str, str]], world: str, cell: int, learner: str):
    """Per checkpoint hour, the policy and lived regrets over the seeds."""
    policy: dict[float, list[float]] = defaultdict(list)
    lived: dict[float, list[float]] = defaultdict(list)
    for r in curves:
        if r["world"] != world or int(r["cell"]) != cell or r["learner"] != learner:
            continue
        h = float(r["checkpoint_h"])
        if (x := _float(r["policy_regret"])) is not None:
            policy[h].append(x)
        if (x := _float(r["lived_regret"])) is not None:
            lived[h].append(x)
    return policy, lived


def _band(ax: Axes, xs: Sequence[float], samples: Sequence[Sequence[float]], **style) -> None:
    means, lows, highs = [], [], []
    for s in samples:
        m, (lo, hi) = mean_ci(list(s))
        means.append(math.nan if m is None else m)
        lows.append(math.nan if lo is None else lo)
        highs.append(math.nan if hi is None else hi)
    line = ax.plot(xs, means, marker=style.pop("marker", "o"), ms=4, **style)[0]
    ax.fill_between(xs, lows, highs, color=line.get_color(), alpha=0.18, lw=0)


def _finals(curves: Sequence[Mapping[str, str]], world: str, cell: int, learner: str):
    policy, _ = _per_seed(curves, world, cell, learner)
    return policy[max(policy)] if policy else []


def _figure(panels: int):
    from matplotlib.figure import Figure

    cols = _columns(panels)
    return Figure(figsize=(max(6.4, 5.6 * cols), 4.4 * math.ceil(panels / cols)))


def _regret_of(cell: Mapping[str, Any], baseline: str) -> float:
    o, b = cell["oracle"]["value"], cell["baselines"][baseline]["value"]
    return math.nan if o is None or b is None else o - b


def _axis_figure(cells, axis: str, worlds: Mapping[str, str], ylabel: str, title: str, draw):
    """A figure against ``axis`` with one panel per world and other axes' values;
    ``draw(ax, world, cells_along_axis, xs)`` fills a panel."""
    groups = _groups(cells, axis)
    fig = _figure(len(groups))
    fixed = [k for k in _axes_of(cells) if k != axis]
    for i, ((world, _), here) in enumerate(groups.items()):
        cols = _columns(len(groups))
        ax = fig.add_subplot(math.ceil(len(groups) / cols), cols, i + 1)
        draw(ax, world, here, [float(c["settings"][axis]) for c in here])
        ax.set_xlabel(axis)
        ax.set_ylabel(ylabel)
        ax.set_title(_title(here[0], fixed, worlds), fontsize=8.5)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def regret_figure(
    cells: Sequence[Mapping[str, Any]],
    curves: Sequence[Mapping[str, Any]],
    axis: str,
    worlds: Mapping[str, str],
) -> Figure:
    """Final policy regret against ``axis``, one panel per world and other axes' values."""

    def draw(ax, world, here, xs) -> None:
        for lid in _learners(cells):
            samples = [_finals(curves, world, int(c["cell"]), lid) for c in here]
            _band(ax, xs, samples, color=colour(lid), label=lid)
        for name in ("paper", "random"):  # the scale: what knowing nothing, or Fig. 7, costs
            ys = [_regret_of(c, name) for c in here]
            ax.plot(xs, ys, color=colour(name), lw=1, ls="--", label=f"{name} (baseline)")
        ax.axhline(0, color=colour("oracle"), lw=0.8, ls=":")

    return _axis_figure(
        cells,
        axis,
        worlds,
        "final policy regret (wellbeing points)",
        f"Final regret against {axis}\n(95 % CI over the learning households)",
        draw,
    )


def tte_figure(
    cells: Sequence[Mapping[str, Any]], axis: str, worlds: Mapping[str, str], end_h: float
) -> Figure:
    """Median time to ε against ``axis``; "never" (censored) as an open marker at the end."""

    def draw(ax, world, here, xs) -> None:
        for i, lid in enumerate(_learners(cells)):
            ys = [c["learners"][lid]["time_to_eps_h"] for c in here]
            # A line joins measured times only: a censored one ("never") is no time to join.
            measured = [float("nan") if y is None else y for y in ys]
            ax.plot(xs, measured, color=colour(lid), label=lid)
            got = [(x, y) for x, y in zip(xs, ys, strict=True) if y is not None]
            never = [x for x, y in zip(xs, ys, strict=True) if y is None]
            ax.scatter([x for x, _ in got], [y for _, y in got], color=colour(lid), s=22)
            # Each learner's "never" a little above the last's, so that none hides another.
            at = end_h * (1 + 0.025 * i)
            ax.scatter(never, [at] * len(never), facecolors="none", edgecolors=colour(lid), s=40)
        ax.axhline(end_h, color="#999999", lw=0.8, ls="--")
        # Above the open markers (at most 1.05 x the end), so that it covers none of them.
        ax.text(
            0.99,
            end_h * 1.09,
            "never (censored)",
            transform=ax.get_yaxis_transform(),
            fontsize=7,
            ha="right",
            va="bottom",
            color="#666666",
        )
        ax.set_ylim(0, end_h * 1.18)

    return _axis_figure(
        cells,
        axis,
        worlds,
        "median time to ε (simulated h)",
        f"Median time to ε against {axis}\n(open marker: fewer than half reach ε)",
        draw,
    )


def curves_figure(
    cells: Sequence[Mapping[str, Any]],
    curves: Sequence[Mapping[str, Any]],
    world: str,
    worlds: Mapping[str, str],
) -> Figure:
    """Policy regret (solid) and lived regret (dotted) over simulated time, a panel per cell."""
    from matplotlib.figure import Figure

    here = [c for c in cells if c["world"] == world]
    cols = min(len(here), 3)
    rows = math.ceil(len(here) / cols)
    fig = Figure(figsize=(5.2 * cols, 3.8 * rows))
    first = None
    for i, c in enumerate(here):
        ax = fig.add_subplot(rows, cols, i + 1, sharey=first)
        first = first or ax
        for lid in _learners(cells):
            policy, lived = _per_seed(curves, world, int(c["cell"]), lid)
            hs = sorted(policy)
            _band(ax, hs, [policy[h] for h in hs], color=colour(lid), label=lid, marker="")
            lh = sorted(lived)
            means = [sum(lived[h]) / len(lived[h]) for h in lh]
            ax.plot(lh, means, color=colour(lid), ls=":", lw=1)
        eps = c.get("epsilon")
        if eps is not None:
            ax.axhline(eps, color="#999999", lw=0.8, ls="--")
        ax.axhline(0, color=colour("oracle"), lw=0.8)
        ax.set_title(f"{cell_label(c)}", fontsize=9)
        ax.set_xlabel("simulated hours")
        ax.set_ylabel("regret (wellbeing points)")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7)
    extra = f" ({worlds[world]})" if worlds.get(world) else ""
    fig.suptitle(
        f"Learning curves, world {world}{extra}: policy regret (solid, 95 % CI), lived regret "
        "(dotted), ε (dashed)",
        fontsize=10,
    )
    fig.tight_layout()
    return fig


def _slug(text: str) -> str:
    """A file-name part: an axis's whole path (two axes may end alike), or a world's name."""
    return outputs.safe_component(text.replace(".", "-"), "axis")


def draw(folder: Path) -> list[str]:
    """Draw every figure of the study in ``folder`` into ``folder/figures``; returns their
    paths relative to the folder."""
    import matplotlib

    matplotlib.use("Agg")
    cells, curves = load(folder)
    worlds = {
        c["world"]: ", ".join(f"{_short(k)}={_v(v)}" for k, v in (c.get("world_set") or {}).items())
        for c in cells
    }
    meta = {"Software": f"minisim {__version__}"}
    written: list[str] = []

    def save(fig, name: str) -> None:
        path = folder / FIGURES / name
        outputs.write_figure(fig, path, dpi=100, metadata=meta)
        written.append(f"{FIGURES}/{name}")

    hours = [_float(r["checkpoint_h"]) for r in curves]
    end_h = max((h for h in hours if h is not None), default=1.0)
    for axis in _axes_of(cells):
        if all(isinstance(c["settings"][axis], int | float) for c in cells):
            save(regret_figure(cells, curves, axis, worlds), f"regret-vs-{_slug(axis)}.png")
            save(tte_figure(cells, axis, worlds, end_h), f"time-to-eps-vs-{_slug(axis)}.png")
    for world in dict.fromkeys(c["world"] for c in cells):
        save(curves_figure(cells, curves, world, worlds), f"learning-curves-{_slug(world)}.png")
    return written
