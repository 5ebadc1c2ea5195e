"""Metrics on a run's series (docs/model.md §9) as pure functions: no simulation, no
configuration."""

from __future__ import annotations

import math
from collections.abc import Callable, Collection, Sequence


def tied_states(q: Sequence[Sequence[float]]) -> list[int]:
    """The states whose greedy maximum is shared by two or more actions, in order.

    ``q`` is a Q table, one row per state (a numpy array or nested lists). A state never
    updated still holds ``q_init`` in every entry, so it is a tie too. The learners' greedy
    policy breaks a tie by the lowest index (sleep), which is an action a policy must take,
    not something the learner learnt: metrics treat such a state as a tie (docs/model.md §9).
    """
    out = []
    for s, row in enumerate(q):
        values = list(row)
        if values.count(max(values)) > 1:
            out.append(s)
    return out


def agreeing_states(
    policy: Sequence[int], reference: Sequence[int], tied: Collection[int] = ()
) -> list[bool]:
    """Per state, whether the policy agrees with the reference: the same action, and the
    state is not in ``tied`` (a tied argmax agrees with nothing, see :func:`tied_states`)."""
    tied = set(tied)
    return [
        s not in tied and a == b for s, (a, b) in enumerate(zip(policy, reference, strict=True))
    ]


def policy_agreement(
    policy: Sequence[int], reference: Sequence[int], tied: Collection[int] = ()
) -> int:
    """How many states a greedy policy shares with the reference (the paper's Fig. 7 policy),
    counting only states whose argmax is unique: pass the learner's :func:`tied_states` as
    ``tied``. A hand-written rule has no ties (the default)."""
    return sum(agreeing_states(policy, reference, tied))


def window_means(
    t_ms: Sequence[int], values: Sequence[float], end_ms: int, window_ms: int
) -> tuple[float | None, float | None]:
    """Means of regular samples in the first window ``[0, window)`` and the last
    ``[end - window, end)``; None for a window with no sample.

    Both windows are half-open on the same side, as the sampler is: the robot samples at
    t = 0, every, 2·every, ... and a run covers ``[0, end)`` (the instant ``end`` itself is not
    simulated), so with ``window`` a multiple of ``every`` both windows hold
    ``window / every`` samples. A window longer than the run covers the whole run.
    """
    start_last = end_ms - window_ms
    first = [v for t, v in zip(t_ms, values, strict=True) if t < window_ms]
    last = [v for t, v in zip(t_ms, values, strict=True) if start_last <= t < end_ms]
    return (
        sum(first) / len(first) if first else None,
        sum(last) / len(last) if last else None,
    )


def executions_series(
    states: Sequence[int],
    actions: Sequence[int],
    q_after: Sequence[float],
    state: int,
    action: int,
) -> list[float]:
    """D-14's series: Q(state, action) after each real execution of that pair, in order."""
    return [
        q for s, a, q in zip(states, actions, q_after, strict=True) if s == state and a == action
    ]


def converged_value(series: Sequence[float]) -> float:
    """D-14: q∞, the mean of the series' last 10 % (at least one value).

    Every D-14 function reads ``series`` only by ``len``, a slice, iteration and ``reversed``,
    so a :class:`~minisim.measure.tally.SpilledSeries` (mostly on disk) serves as well as a list."""
    tail = series[-max(1, math.ceil(len(series) / 10)) :]
    return math.fsum(tail) / len(tail)


def convergence_step(series: Sequence[float]) -> int | None:
    """D-14: how many executions the series needed to settle: the 1-based index of the first
    value from which every value stays within max(0.05·|q∞|, 0.05) of q∞ (1 if it never left).
    A series whose last value is still outside counts its full length; None if empty."""
    if not series:
        return None
    q_inf = converged_value(series)
    tolerance = max(0.05 * abs(q_inf), 0.05)
    n = step = len(series)
    for q in reversed(series):  # from the end, while the values stay within the tolerance
        if not abs(q - q_inf) <= tolerance:  # (a NaN stops it, as it always did)
            break
        step -= 1
    return step + 1 if step < n else n


def stability_mse(series: Sequence[float]) -> float | None:
    """D-14: the mean squared error of the whole series against q∞ (None if empty)."""
    if not series:
        return None
    q_inf = converged_value(series)
    return sum((q - q_inf) ** 2 for q in series) / len(series)


def reference_series(
    states: Sequence[int],
    actions: Sequence[int],
    q_after: Sequence[float],
    policy: Sequence[int],
) -> list[list[float]]:
    """Per state s, D-14's series for (s, policy[s]) (:func:`executions_series` of every state
    at once: one pass over the run, not one per state)."""
    by_state: list[list[float]] = [[] for _ in policy]
    for s, a, q in zip(states, actions, q_after, strict=True):
        if a == policy[s]:
            by_state[s].append(q)
    return by_state


def state_convergence(
    states: Sequence[int],
    actions: Sequence[int],
    q_after: Sequence[float],
    policy: Sequence[int],
) -> list[tuple[int, float] | None]:
    """Per state s, D-14's (convergence step, MSE) of the series of (s, policy[s]); None for a
    state whose reference action never ran."""
    return series_convergence(reference_series(states, actions, q_after, policy))


def series_convergence(
    by_state: Sequence[Sequence[float]],
) -> list[tuple[int, float] | None]:
    """Per state, D-14's (convergence step, MSE) of its series; None for an empty one."""
    return [
        (convergence_step(series), stability_mse(series)) if len(series) else None
        for series in by_state
    ]


def average_convergence(
    figures: Sequence[tuple[int, float] | None], among: Collection[int] | None = None
) -> dict[str, float | int | None]:
    """D-14's means over the states of ``among`` (default: every state with a series).

    ``figures`` is :func:`state_convergence`'s list; a state of ``among`` without a series is
    an error (compare learners only on states all of them have, :func:`common_states`).
    Returns the mean convergence step, the mean MSE and how many states entered the means.
    """
    chosen = [s for s, f in enumerate(figures) if f is not None] if among is None else among
    steps, errors = [], []
    for s in sorted(chosen):
        f = figures[s]
        if f is None:
            raise ValueError(f"state {s} has no D-14 series")
        steps.append(f[0])
        errors.append(f[1])
    return {
        "convergence_steps_mean": sum(steps) / len(steps) if steps else None,
        "mse_mean": sum(errors) / len(errors) if errors else None,
        "convergence_states": len(steps),
    }


def common_states(per_learner: Sequence[Sequence[tuple[int, float] | None]]) -> list[int]:
    """The states that have a D-14 series for every learner (:func:`state_convergence` of
    each), in order: the set on which D-14 compares learners that lived different runs."""
    if not per_learner:
        return []
    return [
        s
        for s in range(len(per_learner[0]))
        if all(figures[s] is not None for figures in per_learner)
    ]


def convergence_summary(
    states: Sequence[int],
    actions: Sequence[int],
    q_after: Sequence[float],
    policy: Sequence[int],
) -> dict[str, float | int | None]:
    """D-14 averaged over the states whose reference action was executed at least once.

    ``policy[s]`` is the reference action a*(s) (the paper's Fig. 7 policy). Returns the mean
    convergence step, the mean MSE and how many states entered the means.
    """
    return average_convergence(state_convergence(states, actions, q_after, policy))


def visit_temperatures(
    states: Sequence[int], temperature: Callable[[int], float | None]
) -> list[float | None]:
    """The exploration temperature each real step was chosen at: T(t_A(s)) with t_A(s) the real
    actions taken in s before that step (docs/model.md §7; what the learner saw when it
    selected)."""
    seen: dict[int, int] = {}
    out = []
    for s in states:
        n = seen.get(s, 0)
        out.append(temperature(n))
        seen[s] = n + 1
    return out


def binned_means(
    t_ms: Sequence[int], values: Sequence[float | None], bin_ms: int, end_ms: int
) -> list[float | None]:
    """Means of the values in consecutive bins ``[k*bin, (k+1)*bin)`` up to ``end_ms`` (None for
    an empty bin or one of None values only); a value at exactly ``end_ms`` joins the last bin."""
    n_bins = max(1, math.ceil(end_ms / bin_ms))
    sums = [0.0] * n_bins
    counts = [0] * n_bins
    for t, v in zip(t_ms, values, strict=True):
        if v is None:
            continue
        k = min(t // bin_ms, n_bins - 1)
        sums[k] += v
        counts[k] += 1
    return [s / c if c else None for s, c in zip(sums, counts, strict=True)]


def binned_counts(
    t_ms: Sequence[int], labels: Sequence[int], n_labels: int, bin_ms: int, end_ms: int
) -> list[list[int]]:
    """Per bin (as :func:`binned_means`), how often each label 0..n_labels-1 occurred."""
    n_bins = max(1, math.ceil(end_ms / bin_ms))
    out = [[0] * n_labels for _ in range(n_bins)]
    for t, label in zip(t_ms, labels, strict=True):
        out[min(t // bin_ms, n_bins - 1)][label] += 1
    return out


def mean_ci(values: Sequence[float]) -> tuple[float | None, tuple[float | None, float | None]]:
    """Mean and 95 % Student-t confidence interval (None where undefined)."""
    xs = [v for v in values if v is not None]
    if not xs:
        return None, (None, None)
    mean = sum(xs) / len(xs)
    if len(xs) < 2:
        return mean, (None, None)
    sd = math.sqrt(sum((x - mean) ** 2 for x in xs) / (len(xs) - 1))
    from minisim.measure.t_quantiles import t975  # a table: no scipy.stats on a run's path

    half = t975(len(xs) - 1) * sd / math.sqrt(len(xs))
    return mean, (mean - half, mean + half)
