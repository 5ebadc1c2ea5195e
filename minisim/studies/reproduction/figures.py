"""The reproduction report's figures (PNG, matplotlib's Agg backend: no screen needed).

Fig. 5: MSE and steps to converge per learner (D-14), bars with 95 % CIs over the seeds, the
paper's values marked. Fig. 6: Q(s, a*) against real executions, one panel per state, one seed
and the spread over seeds. Fig. 7: Dyna-Q+'s final Q table as a green-to-red heatmap, the greedy
action framed and the paper's action marked where it differs. Fig. 8: wellbeing over the first
300 minutes and the last 5. ``learning``: temperature and action frequencies over time. Fig. 5
and 7 are drawn from the runs' summaries, the others from their series
(:mod:`minisim.runner.figure_series`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from minisim.measure.metrics import mean_ci  # noqa: E402
from minisim.model.spaces import BEHAVIOURS, LEARNER_IDS, PAPER_POLICY, STATE_LABELS  # noqa: E402
from minisim.report.style import COLOURS  # noqa: E402
from minisim.runner import outputs  # noqa: E402
from minisim.runner.figure_series import learner_series  # noqa: E402

#: §VI's figures: steps to converge, and the MSE bounds (below for Dyna-Q+, above for the others).
PAPER_STEPS = {"dyna_q_plus": 46, "q_lambda": 68, "q_learning": 75}
PAPER_MSE = {"dyna_q_plus": 0.01, "q_lambda": 0.02, "q_learning": 0.015}


def fig5(summaries: Sequence[Mapping[str, Any]], path: Path, title: str) -> Path:
    """Bars of the mean MSE and steps to converge per learner, 95 % CI whiskers, paper marks."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for ax, key, paper, label in (
        (axes[0], "mse_mean", PAPER_MSE, "MSE against q∞ (D-14)"),
        (axes[1], "convergence_steps_mean", PAPER_STEPS, "real steps to converge (D-14)"),
    ):
        means, errors = [], [[], []]
        for lid in LEARNER_IDS:
            mean, (low, high) = mean_ci([s["learners"][lid][key] for s in summaries])
            means.append(mean or 0.0)
            errors[0].append(0.0 if low is None else mean - low)
            errors[1].append(0.0 if high is None else high - mean)
        x = range(len(LEARNER_IDS))
        ax.bar(x, means, yerr=errors, capsize=4, color=["#4c72b0", "#c44e52", "#55a868"])
        ax.scatter(
            x,
            [paper[lid] for lid in LEARNER_IDS],
            marker="D",
            s=40,
            color="crimson",
            zorder=3,
            label="paper (§VI; MSE: its bound)",
        )
        tops = [m + e for m, e in zip(means, errors[1], strict=True)]
        ax.set_ylim(0, 1.2 * max([*tops, *(paper[lid] for lid in LEARNER_IDS)]) or 1)
        ax.set_xticks(list(x), LEARNER_IDS)
        ax.set_ylabel(label)
        ax.legend(loc="upper right", fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    outputs.write_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def fig7(q_table: Sequence[Sequence[float]], path: Path, title: str) -> Path:
    """The Q table as a heatmap (green high, red low), greedy action framed, paper's dotted."""
    fig, ax = plt.subplots(figsize=(8, 7))
    image = ax.imshow(q_table, cmap="RdYlGn", aspect="auto")
    fig.colorbar(image, ax=ax, label="Q(s, a)")
    for s, row in enumerate(q_table):
        greedy = max(range(len(row)), key=row.__getitem__)
        ax.add_patch(Rectangle((greedy - 0.5, s - 0.5), 1, 1, fill=False, lw=2, ec="black"))
        if PAPER_POLICY[s] != greedy:
            ax.plot(PAPER_POLICY[s], s, marker="o", ms=7, mfc="none", mec="blue", mew=2)
    ax.set_xticks(range(len(BEHAVIOURS)), BEHAVIOURS, rotation=35, ha="right")
    ax.set_yticks(range(len(STATE_LABELS)), STATE_LABELS)
    ax.set_title(
        title + "\nframed: greedy action; blue circle: the paper's action where it differs",
        fontsize=9,
    )
    fig.tight_layout()
    outputs.write_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


BAND = (10, 90)  # the percentiles of the spread over seeds


def _band(rows: Sequence[Sequence[float | None]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Index, low and high percentile over the rows (seeds) where at least two have a value."""
    width = max((len(r) for r in rows), default=0)
    grid = np.full((len(rows), width), np.nan)
    for i, r in enumerate(rows):
        grid[i, : len(r)] = [np.nan if v is None else v for v in r]
    enough = np.sum(~np.isnan(grid), axis=0) >= 2
    x = np.flatnonzero(enough)
    if not x.size:
        return x, x.astype(float), x.astype(float)
    low, high = np.nanpercentile(grid[:, enough], BAND, axis=0)
    return x, low, high


def fig6(runs: Sequence[Mapping[str, Any]], path: Path, title: str) -> Path:
    """16 panels: Q(s, a*) after each real execution of (s, a*), the first run's line and the
    10-90 % band over all runs, per learner."""
    fig, axes = plt.subplots(4, 4, figsize=(14, 11))
    per_run = [learner_series(r, "q_star") for r in runs]
    for s, ax in enumerate(axes.flat):
        for lid in LEARNER_IDS:
            if lid not in per_run[0]:
                continue
            first = per_run[0][lid][s]
            ax.plot(range(1, len(first) + 1), first, color=COLOURS[lid], lw=1.2, label=lid)
            x, low, high = _band([r[lid][s] for r in per_run])
            ax.fill_between(x + 1, low, high, color=COLOURS[lid], alpha=0.15, lw=0)
        ax.set_title(f"{STATE_LABELS[s]} → {BEHAVIOURS[PAPER_POLICY[s]]}", fontsize=8)
        ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("real executions of (s, a*)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("Q(s, a*)", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    outputs.write_figure(fig, path, dpi=90)
    plt.close(fig)
    return path


def _robot_lines(ax, runs: Sequence[Mapping[str, Any]], key: str, x_of) -> None:
    for name in runs[0]["robots"]:
        colour = COLOURS.get(name, "black")
        first = runs[0]["robots"][name][key]
        ax.plot(x_of(first["t_s"]), first["w"], color=colour, lw=1, label=f"{name}, first seed")
        rows = [r["robots"][name][key]["w"] for r in runs]
        x, low, high = _band(rows)
        if x.size:
            t = x_of(first["t_s"])
            ax.fill_between(np.asarray(t)[x], low, high, color=colour, alpha=0.15, lw=0)


def fig8(runs: Sequence[Mapping[str, Any]], path: Path, title: str) -> Path:
    """Wellbeing (Eq. 10) over the first 300 minutes and over the last 5, first run and band."""
    fig, (head, tail) = plt.subplots(1, 2, figsize=(11, 3.8), width_ratios=(3, 1))
    _robot_lines(head, runs, "wellbeing_head", lambda t: [v / 60 for v in t])
    end = runs[0]["sim_seconds"]
    _robot_lines(tail, runs, "wellbeing_tail", lambda t: [(v - end) / 60 for v in t])
    for ax, label in ((head, "minutes from the start"), (tail, "minutes before the end")):
        ax.set_xlabel(label)
        ax.set_ylim(0, 100)
        ax.axhspan(60, 85, color="gold", alpha=0.12, lw=0)
    head.axhline(30, color="grey", ls=":", lw=1)
    head.set_ylabel("wellbeing (Eq. 10)")
    head.legend(fontsize=7, loc="upper left")
    head.set_title("first 300 min (dotted: the paper's 30)", fontsize=9)
    tail.set_title("last 5 min (band: the paper's 60-85)", fontsize=9)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    outputs.write_figure(fig, path, dpi=100)
    plt.close(fig)
    return path


def learning(runs: Sequence[Mapping[str, Any]], path: Path, title: str) -> Path:
    """Temperature of the real steps per hour (log scale) and the share of each behaviour per
    hour (mean over runs): how long the robot explores, and what it ends up doing."""
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(11, 7), sharex=True)
    hours = runs[0]["bin_seconds"] / 3600
    per_run = [learner_series(r, "temperature") for r in runs]
    for lid in LEARNER_IDS:
        if lid not in per_run[0]:
            continue
        first = per_run[0][lid]
        days = [k * hours / 24 for k in range(len(first))]
        top.plot(days, [np.nan if v is None else v for v in first], color=COLOURS[lid], label=lid)
        x, low, high = _band([r[lid] for r in per_run])
        top.fill_between(np.asarray(days)[x], low, high, color=COLOURS[lid], alpha=0.15, lw=0)
    top.set_yscale("log")
    top.set_ylabel("temperature T(s) of the step")
    top.legend(fontsize=7)
    robots = runs[0]["robots"]
    name = next((n for n in ("robot", "dyna_q_plus") if n in robots), next(iter(robots)))
    counts = np.sum([np.asarray(r["robots"][name]["actions"], float) for r in runs], axis=0)
    totals = counts.sum(axis=1, keepdims=True)
    shares = np.divide(counts, totals, out=np.zeros_like(counts), where=totals > 0)
    days = [k * hours / 24 for k in range(len(shares))]
    bottom.stackplot(days, shares.T, labels=BEHAVIOURS, alpha=0.85)
    bottom.set_ylim(0, 1)
    bottom.set_ylabel(f"share of behaviours ({name}, all seeds)")
    bottom.set_xlabel("days")
    bottom.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    outputs.write_figure(fig, path, dpi=100)
    plt.close(fig)
    return path
