"""People coming to and leaving the robot (docs/model.md §10): daily scripts with jitter, or Poisson
arrivals with a time-of-day rate profile.

A person's whole life is drawn from its own stream and never depends on the robot, so every twin
and every learner meets exactly the same people (D-13).
"""

from __future__ import annotations

from collections.abc import Iterator

from minisim.model.config import DAY, HOUR, Person, Poisson, Scripted
from minisim.rng import Stream


def scripted_intervals(
    schedule: Scripted, stream: Stream, start_tod_ms: int, duration_ms: int
) -> Iterator[tuple[int, int]]:
    """Presence intervals ``[arrive, leave)`` in run time for a scripted person.

    Each day's visits are the script's, each end point moved by an independent uniform jitter in
    [-jitter, +jitter]. Two variates are drawn per visit per day whatever happens to the visit, so
    the stream's use does not depend on the run's length. A jittered visit that would start before
    the previous one ended starts when it ended; one left empty is skipped. The day before the
    start is included so a visit crossing midnight into the start is honoured.
    """
    prev_end = 0
    day = -1
    j = schedule.jitter_ms
    while True:
        base = day * DAY - start_tod_ms
        if base > duration_ms:
            return
        for visit in schedule.visits:
            a = base + visit.start_ms + round((2 * stream.uniform() - 1) * j)
            b = base + visit.end_ms + round((2 * stream.uniform() - 1) * j)
            a = max(a, prev_end, 0)
            if b > a:
                if a >= duration_ms:
                    return
                yield a, b
                prev_end = b
        day += 1


def _rate_at(schedule: Poisson, tod_ms: int) -> float:
    """Arrivals per hour at a time of day (windows may pass midnight)."""
    for w in schedule.arrivals:
        if w.start_ms <= tod_ms < w.end_ms or w.start_ms <= tod_ms + DAY < w.end_ms:
            return w.per_hour
    return 0.0


def poisson_intervals(
    schedule: Poisson, stream: Stream, start_tod_ms: int, duration_ms: int
) -> Iterator[tuple[int, int]]:
    """Intervals with the robot of a Poisson person: a non-homogeneous Poisson arrival process
    while away from it (thinning against the profile's peak rate), each stay drawn from
    ``schedule.stay``."""
    peak = max((w.per_hour for w in schedule.arrivals), default=0.0)
    if peak <= 0:
        return
    mean_gap = HOUR / peak
    t = 0.0
    while True:
        t += stream.exponential(mean_gap)
        if t >= duration_ms:
            return
        u = stream.uniform()
        if u * peak < _rate_at(schedule, (start_tod_ms + int(t)) % DAY):
            arrive = round(t)
            leave = arrive + schedule.stay.sample(stream)
            yield arrive, leave
            t = float(leave)


def intervals(
    person: Person, stream: Stream, start_tod_ms: int, duration_ms: int
) -> Iterator[tuple[int, int]]:
    """Presence intervals of any person, in run time, increasing and disjoint."""
    if isinstance(person.schedule, Scripted):
        return scripted_intervals(person.schedule, stream, start_tod_ms, duration_ms)
    return poisson_intervals(person.schedule, stream, start_tod_ms, duration_ms)
