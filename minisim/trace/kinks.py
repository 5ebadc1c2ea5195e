"""Where a batch of drive-path segments changes slope: the lossless trace's points, vectorised.

A robot's six clock variables (four drives, two stimuli) move at constant per-tick rates between
two records, clipped to their bounds (D-1): each is linear on a segment except where it reaches
a bound, and a drive's deficit |x - ideal| turns where the drive crosses its ideal. The writer
logs a variable's value only at those ticks (and at a segment's first tick when its step into
it differs from its step out), so linear interpolation between points gives every tick.

:func:`segment_points` is the rule of
:meth:`minisim.trace.drive_points._DrivePoints._close_segment` for many segments at once, in
integer arithmetic (fixed point) and with the same float divisions, so it gives the same ticks
as that scalar rule (tests compare them on random segments). Profiled, the scalar rule was the
largest single cost of writing a trace."""

from __future__ import annotations

import numpy as np

#: A pending segment's row: start tick, span (ticks), has a previous segment, its span, then
#: the six values at the start, their rates, and the previous segment's values and rates.
START, SPAN, HAS_PREV, PREV_SPAN = 0, 1, 2, 3
VALUES, RATES, PREV_VALUES, PREV_RATES = slice(4, 10), slice(10, 16), slice(16, 22), slice(22, 28)
ROW = 28
_KEY = 1 << 32  # ticks of a run stay far below 2**32 (about 27 years of 0.2 s ticks)


def segment_points(
    rows: np.ndarray, lo: np.ndarray, hi: np.ndarray, ideals: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points to log for segments ``rows`` (N x :data:`ROW` int64, in time order per robot).

    Returns ``(segment, group, tick)``: the row index, 0 for the drives or 1 for the stimuli
    (one message holds a group's variables) and the tick of each point, sorted by segment,
    group and tick, each point once. ``lo``/``hi`` are the six bounds and ``ideals`` the four
    drives' ideals, in fixed point.
    """
    start, span = rows[:, START, None], rows[:, SPAN, None]
    has_prev = rows[:, HAS_PREV, None].astype(bool)
    x0, r = rows[:, VALUES], rows[:, RATES]
    # The previous segment's last tick (unclipped: a variable held at a bound there is clipped
    # to it, as the clock does at every tick).
    xp = rows[:, PREV_VALUES] + (rows[:, PREV_SPAN, None] - 1) * rows[:, PREV_RATES]
    before = np.clip(xp, lo, hi)
    # Held at a bound for the whole segment: a point at the start only if it moved into the
    # bound on the previous segment's last step.
    held = has_prev & (((x0 == lo) & (r <= 0)) | ((x0 == hi) & (r >= 0)))
    held_kink = (xp != x0) & (before != x0)
    after = np.clip(x0 + r, lo, hi)
    kink = ~has_prev | ((x0 - before) != (after - x0))
    d0, db = np.abs(x0[:, :4] - ideals), np.abs(before[:, :4] - ideals)
    da = np.abs(after[:, :4] - ideals)
    kink[:, :4] |= (d0 - db) != (da - d0)  # the deficit turns at the start
    at_start = np.where(held, held_kink, kink)
    # Reaching a bound: the last step onto it is usually partial, so the tick before and the
    # tick of the bound (a bound at the segment's end belongs to the next segment).
    safe = np.where(r == 0, 1, r)
    up, down = (r > 0) & (x0 < hi), (r < 0) & (x0 > lo)
    k = np.where(up, -((x0 - hi) // safe), np.where(down, -((lo - x0) // -safe), span + 1))
    moving = ~held
    reach_before = moving & (k <= span)
    reach_at = moving & (k < span)
    # Crossing the ideal (drives whose ideal lies inside their range): both ticks around.
    inner = (lo[:4] < ideals) & (ideals < hi[:4])
    with np.errstate(divide="ignore", invalid="ignore"):
        kf = (ideals - x0[:, :4]) / safe[:, :4]
    cross = moving[:, :4] & (r[:, :4] != 0) & inner & (kf > 0) & (kf < span)
    ki = np.where(cross, kf, 0).astype(np.int64)  # int(): kf > 0, so the floor

    n = rows.shape[0]
    seg = np.broadcast_to(np.arange(n)[:, None], (n, 6))
    group = np.broadcast_to((np.arange(6) >= 4).astype(np.int64), (n, 6))
    starts = np.broadcast_to(start, (n, 6))
    spans = np.broadcast_to(span, (n, 6))
    seg4, group4, starts4 = seg[:, :4], group[:, :4], starts[:, :4]
    parts = [
        (seg[at_start], group[at_start], starts[at_start]),
        (seg[reach_before], group[reach_before], (starts + k - 1)[reach_before]),
        (seg[reach_at], group[reach_at], (starts + k)[reach_at]),
        (seg4[cross], group4[cross], (starts4 + ki)[cross]),
        (
            seg4[cross],
            group4[cross],
            (starts4 + np.minimum(spans[:, :4] - 1, ki + 1))[cross],
        ),
    ]
    s = np.concatenate([p[0] for p in parts])
    g = np.concatenate([p[1] for p in parts])
    t = np.concatenate([p[2] for p in parts])
    key = np.unique((s * 2 + g) * _KEY + t)
    return key // (2 * _KEY), (key // _KEY) % 2, key % _KEY
