"""The value of what a robot lived: the figures policy evaluation compares (pure functions).

The *value* of a run after a warm-up ``w`` is the time-weighted mean of Eq. 10's wellbeing over
``[w, end)``. The wellbeing is sampled every ``[metrics] sample`` from t = 0, so it is the mean of
the samples taken at ``w <= t < end``: each sample stands for the ``sample`` that follows it
(a left Riemann sum; with the default one-minute samples and drives that move at most a few units
per minute between events, it is within a fraction of a unit of the exact integral).

It relates to the summary's wellbeing windows as follows: ``last_5h_mean`` is the same mean over
the last ``[metrics] window`` only; the value covers everything after the warm-up. Steps (real
behaviours) count when they *end* at or after the warm-up: ``reward_per_step`` is the mean Eq. 9
reward of those steps, ``reward_per_hour`` their sum per simulated hour after the warm-up (what
a learner maximising undiscounted reward rate would maximise), ``failure_share`` the fraction of
them that failed at their start or lost what they needed (D-6).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from minisim.events import SUCCESS
from minisim.measure.tally import Tally


def value_figures(tally: Tally, warmup_ms: int, end_ms: int) -> dict[str, Any]:
    """The value and its companions for one robot's run (module docstring), from its streaming
    tally: :func:`figures` of the same samples and steps, without keeping them."""
    return tally.value(warmup_ms, end_ms)


def figures(
    sample_t_ms: Sequence[int],
    wellbeing: Sequence[float],
    step_t_ms: Sequence[int],
    reward: Sequence[float],
    outcome: Sequence[str],
    warmup_ms: int,
    end_ms: int,
) -> dict[str, Any]:
    """``wellbeing`` (the value), ``reward_per_step``, ``reward_per_hour``, ``failure_share``
    and ``steps`` after ``warmup_ms``; None where nothing falls after it."""
    kept = [w for t, w in zip(sample_t_ms, wellbeing, strict=True) if warmup_ms <= t < end_ms]
    rewards = []
    failed = 0
    for t, r, o in zip(step_t_ms, reward, outcome, strict=True):
        if t >= warmup_ms:
            rewards.append(r)
            failed += o != SUCCESS
    hours = max(0, end_ms - warmup_ms) / 3_600_000
    return {
        "wellbeing": sum(kept) / len(kept) if kept else None,
        "reward_per_step": sum(rewards) / len(rewards) if rewards else None,
        "reward_per_hour": sum(rewards) / hours if hours > 0 else None,
        "failure_share": failed / len(rewards) if rewards else None,
        "steps": len(rewards),
        "samples": len(kept),
    }
