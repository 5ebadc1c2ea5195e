"""The drive model's equations (docs/model.md §1-3, §6, §9) as pure functions.

No SimPy and no configuration objects here: plain numbers in, plain numbers out, so each equation
can be checked against a hand calculation. Indices follow :mod:`minisim.model.spaces` (four drives
in
the order tiredness, boredom, social, knowledge; stimuli user, music).

Values advanced by the clock are kept in fixed point (``FIXED`` units per drive unit, D-1): every
per-tick increment of the paper (0.1, 0.25, 2, ...) is then an exact integer, so the closed-form
integrator and the tick-by-tick reference agree to the bit and take the same decisions, ties
included (boredom and knowledge deficits grow at the same 0.3 per tick).
"""

from __future__ import annotations

from collections.abc import Sequence
from operator import sub

#: Fixed-point units per drive (or stimulus) unit.
FIXED = 1_000_000


def to_fixed(x: float) -> int:
    """A drive value or per-tick rate in fixed point (rounded to 1e-6, D-1)."""
    return round(x * FIXED)


def advance(x0: int, rate: int, ticks: int, lo: int, hi: int) -> int:
    """A variable after ``ticks`` ticks at a constant per-tick ``rate``, clipped to [lo, hi] (D-1).

    With a constant rate a clipped variable stays at its bound, so clipping once at the end equals
    clipping on every tick: ``clip(x0 + k*rate)``.
    """
    x = x0 + ticks * rate
    return lo if x < lo else hi if x > hi else x


def ticks_to_bound(x0: int, rate: int, lo: int, hi: int) -> int | None:
    """First tick k ≥ 1 at which the variable sits on a bound, or None if it never moves there.

    The tick where a variable reaches a bound is where its slope changes without an event; the
    trace needs it to stay lossless (linear interpolation between logged points).
    """
    if rate > 0 and x0 < hi:
        return -((x0 - hi) // rate)  # ceil((hi - x0) / rate)
    if rate < 0 and x0 > lo:
        return -((lo - x0) // -rate)  # ceil((x0 - lo) / -rate)
    return None


def net_rates(drift: Sequence[float], effects: Sequence[float] | None, mode: str) -> list[float]:
    """Per-tick rate of each drive while a behaviour runs (D-4).

    ``add``: drift + effect. ``replace``: a non-zero effect replaces the drift of the variable it
    touches (Table 2's zeros mean "no effect"). ``effects`` None: no behaviour, drift alone.
    """
    if effects is None:
        return list(drift)
    if mode == "add":
        return [d + e for d, e in zip(drift, effects, strict=True)]
    return [e if e != 0 else d for d, e in zip(drift, effects, strict=True)]


def deficits(values: Sequence[float], ideals: Sequence[float]) -> list[float]:
    """``d_i = |x_i - ideal_i|`` (docs/model.md §2)."""
    return [abs(x - i) for x, i in zip(values, ideals, strict=True)]


def motivation(deficit: float, stimulus_sum: float, divisor: float) -> float:
    """Eq. 7 for one motivation some stimuli boost: ``d + d * Σ_k s_k / (N * scale)``.

    ``stimulus_sum``: Σ_k s_k over its N boosting stimuli, added in their order from 0.0;
    ``divisor``: ``N * scale`` (D-2's stimulus_scale). One expression, so that every caller
    (:func:`motivations`, the robot's decisions) gets the same bits.
    """
    return deficit + deficit * stimulus_sum / divisor


def motivations(
    deficit: Sequence[float],
    stimuli: Sequence[float],
    boosts: Sequence[Sequence[int]],
    scale: float,
) -> list[float]:
    """Eq. 7: ``m_i = d_i + d_i * (1/N_i) * Σ_k s_k / scale`` over the N_i stimuli boosting i.

    ``boosts[i]`` lists the stimulus indices boosting motivation i (N_i = 0 gives m_i = d_i);
    ``scale`` is D-2's stimulus_scale (100 by default, 1 for the literal reading).
    """
    out = []
    for d, ks in zip(deficit, boosts, strict=True):
        if ks:
            total = 0.0
            for k in ks:  # a plain loop: this runs at every decision
                total += stimuli[k]
            out.append(motivation(d, total, len(ks) * scale))
        else:
            out.append(d)
    return out


def dominant(
    motivation: Sequence[float],
    threshold: float,
    previous: int | None,
    rule: str = "threshold",
) -> int | None:
    """The dominant motivation (winner-take-all, §IV-B1; D-3).

    ``threshold``: the strongest motivation if it is above the threshold, else ``previous`` (None
    before any motivation has passed it: the robot idles). ``hysteresis``: the current dominant
    gets the threshold as a bonus (the later MiRo reading); with no current dominant (the start
    of a run) there is nothing to give the bonus to, and the threshold rule applies, so both
    readings idle until a motivation first passes the threshold. Ties break in the order Rest,
    Play, Socialise, Learn (the lowest index).
    """
    if rule == "hysteresis" and previous is not None:
        best, best_value = None, float("-inf")
        for i, m in enumerate(motivation):
            v = m + threshold if i == previous else m
            if v > best_value:
                best, best_value = i, v
        return best
    best, best_value = 0, motivation[0]
    for i in range(1, len(motivation)):
        if motivation[i] > best_value:
            best, best_value = i, motivation[i]
    return best if best_value > threshold else previous


def wellbeing(deficit: Sequence[float]) -> float:
    """Eq. 10: ``100 - mean_i d_i``."""
    return 100.0 - sum(deficit) / len(deficit)


def reward(
    before: Sequence[float],
    after: Sequence[float],
    motivation: int,
    seconds: float,
    succeeded: bool,
    deficits_rule: str = "all",
) -> float:
    """Eq. 9: ``(1/t) * (0.5*Δd_mot + 0.5*Σ_i Δd_i)`` on success, -1 on failure (docs/model.md §6).

    ``Δd = d(start) - d(end)``, positive when a deficit fell; ``motivation`` is the dominant one at
    the start. D-8: ``all`` sums all four deficits as printed, ``rest`` all but the dominant one.
    """
    if not succeeded:
        return -1.0
    if len(before) != len(after):
        raise ValueError(f"{len(before)} deficits before, {len(after)} after")
    # map(sub, ...) rather than a comprehension over zip(strict=True): no comprehension frame
    # and no keyword call, and this runs once per behaviour (the same subtractions).
    delta = list(map(sub, before, after))
    total = sum(delta)
    if deficits_rule == "rest":
        total -= delta[motivation]
    return (0.5 * delta[motivation] + 0.5 * total) / seconds
