"""The trade-off between two calibration targets, measured: the frontier (for each level of one
target's band, how close the other comes to its own) and what the robot did in the first window
at a point (why a naive robot lives where it does). docs/model.md §13.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np


def first_window(summaries: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """What the robot did in the first window (Fig. 8a's, the metrics window), averaged over the
    runs: each behaviour's share of the time (a failed behaviour's D-6 time counted as its) and
    failures per hour. Why a naive robot lives where it does, measured."""
    shares: dict[str, list[float]] = {}
    failures = []
    for s in summaries:
        hourly = s.get("hourly")
        hours = (
            max(1, round(s.get("window_seconds", 3600) / hourly["bin_seconds"])) if hourly else 0
        )
        if not hours:
            continue
        run = {b: sum(v[:hours]) / len(v[:hours]) for b, v in hourly["behaviours"].items()}
        for b, x in run.items():
            shares.setdefault(b, []).append(x)
        failures.append(sum(hourly["failures"][:hours]) / len(hourly["failures"][:hours]))
    if not failures:
        return {}
    return {
        "shares": {b: round(float(np.mean(v)), 4) for b, v in shares.items()},
        "failures_per_hour": round(float(np.mean(failures)), 2),
    }


def frontier(
    points: Sequence[Mapping[str, Any]],
    x: str,
    y: str,
    bands: Mapping[str, tuple[float, float]],
    bins: int = 5,
) -> dict[str, Any] | None:
    """The trade-off between two targets, measured: ``x``'s band cut into ``bins`` levels and,
    for each, the evaluated point whose ``x`` mean lies in it and whose ``y`` mean comes
    closest to ``y``'s band (the lowest naive wellbeing for Fig. 8a's "< 30"). Also whether
    any point has both means in their bands (the box) and, if none, the closest point.
    ``None`` when ``x``'s band is not finite."""
    low, high = bands[x]
    if not (math.isfinite(low) and math.isfinite(high)) or high <= low:
        return None
    y_low, y_high = bands[y]
    toward = 1.0 if math.isfinite(y_high) and not math.isfinite(y_low) else -1.0
    if math.isfinite(y_low) and math.isfinite(y_high):
        toward = 0.0  # a two-sided band: the smallest gap alone

    def key(p: Mapping[str, Any]) -> tuple[float, float, int]:
        t = p["targets"][y]
        return (t["gap"], toward * t["mean"] if t["mean"] is not None else math.inf, p["index"])

    edges = np.linspace(low, high, bins + 1)
    levels = []
    for i in range(bins):
        a, b = float(edges[i]), float(edges[i + 1])
        inside = [
            p
            for p in points
            if p["targets"][x]["mean"] is not None
            and a <= p["targets"][x]["mean"] < b + (1e-9 if i == bins - 1 else 0)
        ]
        best = min(inside, key=key) if inside else None
        levels.append(
            {
                "x_from": a,
                "x_to": b,
                "points": len(inside),
                "best": None
                if best is None
                else {
                    "index": best["index"],
                    "values": dict(best["values"]),
                    x: {k: best["targets"][x][k] for k in ("mean", "ci")},
                    y: {k: best["targets"][y][k] for k in ("mean", "ci", "gap")},
                },
            }
        )
    in_box = [
        p["index"] for p in points if p["targets"][x]["gap"] == 0 and p["targets"][y]["gap"] == 0
    ]
    closest = min(
        points,
        key=lambda p: (max(p["targets"][x]["gap"], p["targets"][y]["gap"]), p["index"]),
    )
    return {
        "x": x,
        "y": y,
        "levels": levels,
        "in_box": in_box,
        "meets_both": [
            p["index"] for p in points if p["targets"][x]["met"] and p["targets"][y]["met"]
        ],
        "closest": {
            "index": closest["index"],
            "values": dict(closest["values"]),
            x: closest["targets"][x]["mean"],
            y: closest["targets"][y]["mean"],
        },
    }
