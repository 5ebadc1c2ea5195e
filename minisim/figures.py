"""The reproduction report's figures (PNG, matplotlib's Agg backend: no screen needed).

Fig. 5: MSE and steps to converge per learner (D-14), bars with 95 % CIs over the seeds, the
paper's values marked. Fig. 7: Dyna-Q+'s final Q table as a green-to-red heatmap, the greedy
action framed and the paper's action marked where it differs. Both are drawn from the runs'
summaries alone.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from minisim.reproduce import mean_ci  # noqa: E402
from minisim.spaces import BEHAVIOURS, LEARNER_IDS, PAPER_POLICY, STATE_LABELS  # noqa: E402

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
    fig.savefig(path, dpi=110)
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
