"""The statistics of the robustness study: how far learners are from the oracle over a run, and
whether one learner beats another on the same households (paired by seed).

Pure functions of numbers, deterministic given a seed. ``scipy.stats`` is imported inside the
functions that need it: it costs about half a second, which the CLI must not pay at start-up.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence

import attrs
import numpy as np

_NAN_CI = (math.nan, math.nan)


@attrs.frozen
class Difference:
    """A point estimate, its bootstrap confidence interval and how many seeds it rests on.

    ``ci`` is ``(nan, nan)`` when there is no interval to give (fewer than two seeds)."""

    mean: float
    ci: tuple[float, float]
    n: int


@attrs.frozen
class Improvement:
    """P(X better than Y), its bootstrap confidence interval and the sample sizes behind it
    (X and Y are resampled independently, so they may differ in size)."""

    mean: float
    ci: tuple[float, float]
    n_x: int
    n_y: int


def _vector(values: Sequence[float], name: str) -> np.ndarray:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1:
        raise ValueError(
            f"{name} must be a one-dimensional sequence of numbers, got shape {a.shape}"
        )
    if np.isinf(a).any():
        raise ValueError(f"{name} must not hold infinities")
    return a


def _check_test(confidence: float, n_resamples: int) -> None:
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    if int(n_resamples) != n_resamples or n_resamples < 2:
        raise ValueError(f"n_resamples must be an integer >= 2, got {n_resamples}")


def _curve(checkpoints_h: Sequence[float], regret: Sequence[float]) -> tuple[np.ndarray, ...]:
    t = np.asarray(checkpoints_h, dtype=float)
    r = np.asarray(regret, dtype=float)
    if t.ndim != 1 or r.ndim != 1 or len(t) != len(r):
        raise ValueError(
            f"checkpoints_h and regret must be flat sequences of the same length, "
            f"got shapes {t.shape} and {r.shape}"
        )
    if len(t) == 0:
        raise ValueError("a regret curve needs at least one checkpoint")
    if not np.isfinite(t).all() or not (np.diff(t) > 0).all():
        raise ValueError("checkpoints_h must be finite and strictly increasing")
    return t, r


def policy_regret(oracle_value: float, values: Sequence[float]) -> list[float]:
    """Regret per checkpoint, ``oracle - value``: how much the learner's greedy policy gives up
    against the best known policy. A NaN value (an unjudged checkpoint) stays NaN."""
    if not math.isfinite(oracle_value):
        raise ValueError(f"oracle_value must be finite, got {oracle_value}")
    return [float(oracle_value) - float(v) for v in values]


def regret_area(checkpoints_h: Sequence[float], regret: Sequence[float]) -> float:
    """Area under the regret curve in point·hours (trapezoids between checkpoints).

    One number that rewards learning *early* as well as learning well; a single checkpoint
    spans no time, so its area is 0.0. A NaN regret makes the area NaN."""
    t, r = _curve(checkpoints_h, regret)
    return float(np.sum(np.diff(t) * (r[1:] + r[:-1]) / 2.0))


def time_to_epsilon(
    checkpoints_h: Sequence[float], regret: Sequence[float], epsilon: float
) -> float | None:
    """The first checkpoint from which the regret stays ``<= epsilon`` (there and at every later
    checkpoint); None if the last checkpoint is still above ``epsilon``.

    "Stays" matters: a learner that dips close to the oracle and wanders off has not learnt.
    A NaN regret counts as above ``epsilon`` (nothing shows the learner was close)."""
    if not epsilon > 0:
        raise ValueError(f"epsilon must be > 0, got {epsilon}")
    t, r = _curve(checkpoints_h, regret)
    above = np.flatnonzero(~(r <= epsilon))
    if len(above) == 0:
        return float(t[0])
    last = int(above[-1])
    return None if last == len(t) - 1 else float(t[last + 1])


def default_epsilon(oracle_value: float, random_value: float, fraction: float = 0.02) -> float:
    """The ε of :func:`time_to_epsilon`: ``fraction`` of the gap between the oracle and a random
    policy, so "close to the oracle" is measured in units of what there is to learn.

    Floor: the gap counts as at least ``1e-3 * |oracle|`` and ``1e-9``, so ε > 0 even when the
    oracle is no better than random (a failed search, or a house where nothing matters). The
    floor is tiny and continuous in the gap rather than a jump to a "sensible" tolerance: when
    oracle <= random, any learner at least as good as the oracle has regret <= 0 < ε anyway,
    and one worse than the oracle is also worse than random, so it should not count as close.
    """
    if not (math.isfinite(oracle_value) and math.isfinite(random_value)):
        raise ValueError(f"values must be finite, got {oracle_value} and {random_value}")
    if not fraction > 0:
        raise ValueError(f"fraction must be > 0, got {fraction}")
    gap = max(oracle_value - random_value, 1e-3 * abs(oracle_value), 1e-9)
    return fraction * gap


def _bootstrap_kwargs(stats, seed: int) -> dict:
    """``rng=`` on scipy >= 1.15, ``random_state=`` before it (both take a Generator)."""
    import inspect

    key = "rng" if "rng" in inspect.signature(stats.bootstrap).parameters else "random_state"
    return {key: np.random.default_rng(seed)}


def paired_difference(
    x: Sequence[float],
    y: Sequence[float],
    *,
    seed: int,
    confidence: float = 0.95,
    n_resamples: int = 9999,
) -> Difference:
    """Mean of the per-seed differences ``x - y`` and its paired bootstrap CI.

    Two learners on the same households share the household's luck; differencing per seed
    removes it, so the interval is far narrower than comparing the two means. BCa, falling back
    to percentile when BCa is degenerate (its warnings are swallowed, not leaked). A pair with a
    NaN on either side is dropped. Fewer than two pairs: ``ci = (nan, nan)`` (no interval from
    one seed); all differences equal: ``ci = (d, d)`` exactly (no spread to resample)."""
    a, b = _vector(x, "x"), _vector(y, "y")
    if len(a) != len(b):
        raise ValueError(f"x and y must be paired (same length), got {len(a)} and {len(b)}")
    _check_test(confidence, n_resamples)
    d = (a - b)[~(np.isnan(a) | np.isnan(b))]
    if len(d) == 0:
        return Difference(math.nan, _NAN_CI, 0)
    mean = float(np.mean(d))
    if len(d) == 1:
        return Difference(mean, _NAN_CI, 1)
    if np.all(d == d[0]):
        return Difference(float(d[0]), (float(d[0]), float(d[0])), len(d))
    from scipy import stats

    ci = _NAN_CI
    for method in ("BCa", "percentile"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            warnings.simplefilter("ignore", stats.DegenerateDataWarning)
            res = stats.bootstrap(
                (d,),
                np.mean,
                n_resamples=int(n_resamples),
                vectorized=True,
                confidence_level=confidence,
                method=method,
                **_bootstrap_kwargs(stats, seed),
            )
        ci = (float(res.confidence_interval.low), float(res.confidence_interval.high))
        if not (math.isnan(ci[0]) or math.isnan(ci[1])):
            break
    return Difference(mean, ci, len(d))


def _improvement_matrix(a: np.ndarray, b: np.ndarray, lower_is_better: bool) -> np.ndarray:
    better = a[:, None] < b[None, :] if lower_is_better else a[:, None] > b[None, :]
    return better + 0.5 * (a[:, None] == b[None, :])


def probability_of_improvement(
    x: Sequence[float],
    y: Sequence[float],
    *,
    lower_is_better: bool = True,
    seed: int,
    confidence: float = 0.95,
    n_resamples: int = 2000,
) -> Improvement:
    """P(X better than Y) as rliable defines it: the Mann–Whitney U statistic over all pairs,
    ``mean_ij [x_i better than y_j] + 0.5 [x_i == y_j]``, with rliable's stratified bootstrap
    for one task (x and y resampled independently, percentile interval).

    Unlike a mean difference it says how *often* X wins, whatever the sizes of the wins, so one
    freak household cannot decide it. NaN values are dropped from each sample separately. The
    interval needs two values on each side: otherwise ``ci = (nan, nan)``."""
    a, b = _vector(x, "x"), _vector(y, "y")
    _check_test(confidence, n_resamples)
    a, b = a[~np.isnan(a)], b[~np.isnan(b)]
    if len(a) == 0 or len(b) == 0:
        return Improvement(math.nan, _NAN_CI, len(a), len(b))
    w = _improvement_matrix(a, b, lower_is_better)
    mean = float(np.mean(w))
    if len(a) < 2 or len(b) < 2:
        return Improvement(mean, _NAN_CI, len(a), len(b))
    rng = np.random.default_rng(seed)
    # a resample is a multinomial count per value; its P is count_x · W · count_y / (n_x n_y)
    cx = rng.multinomial(len(a), np.full(len(a), 1 / len(a)), size=int(n_resamples))
    cy = rng.multinomial(len(b), np.full(len(b), 1 / len(b)), size=int(n_resamples))
    boot = np.einsum("ri,ij,rj->r", cx, w, cy) / (len(a) * len(b))
    alpha = 1 - confidence
    low, high = np.quantile(boot, [alpha / 2, 1 - alpha / 2])
    return Improvement(mean, (float(low), float(high)), len(a), len(b))


def iqm(values: Sequence[float]) -> float:
    """Interquartile mean (25 % trimmed mean, as rliable): robust to a few freak households yet
    less noisy than the median. NaN values are dropped; no values gives NaN."""
    a = _vector(values, "values")
    a = a[~np.isnan(a)]
    if len(a) == 0:
        return math.nan
    from scipy import stats

    return float(stats.trim_mean(a, 0.25))
