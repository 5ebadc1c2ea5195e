"""Metrics on a run's series (MODEL.md §9) as pure functions: no simulation, no configuration."""

from __future__ import annotations

from collections.abc import Sequence


def policy_agreement(policy: Sequence[int], reference: Sequence[int]) -> int:
    """How many states a greedy policy shares with the reference (the paper's Fig. 7 policy)."""
    return sum(1 for a, b in zip(policy, reference, strict=True) if a == b)


def window_means(
    t_ms: Sequence[int], values: Sequence[float], end_ms: int, window_ms: int
) -> tuple[float | None, float | None]:
    """Means of regular samples in the first window ``[0, window)`` and the last
    ``(end - window, end]``; None for a window with no sample.

    With samples every ``sample_ms`` from t = 0 both windows hold ``window / sample_ms`` samples.
    """
    first = [v for t, v in zip(t_ms, values, strict=True) if t < window_ms]
    last = [v for t, v in zip(t_ms, values, strict=True) if end_ms - window_ms < t <= end_ms]
    return (
        sum(first) / len(first) if first else None,
        sum(last) / len(last) if last else None,
    )
