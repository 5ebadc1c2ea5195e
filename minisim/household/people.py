"""People coming to and leaving the robot (docs/model.md §10): daily scripts with jitter, or Poisson
arrivals with a time-of-day rate profile, either on chosen weekdays, minus the dates a person is
away or not yet (or no longer) part of the household (D-26).

A person's whole life is drawn from its own stream and never depends on the robot, so every twin
and every learner meets exactly the same people (D-13). Which days a visit happens on and which
dates a person is away never change what is drawn, only what is kept: changing them leaves
every other visit's jitter and every arrival where it was.
"""

from __future__ import annotations

import datetime as dt
import heapq
from collections.abc import Iterable, Iterator

from minisim.household import calendar
from minisim.model.config import DAY, HOUR, Person, Poisson, Scripted
from minisim.rng import Stream
from minisim.units import time_of_day_ms


def scripted_intervals(
    schedule: Scripted, stream: Stream, start_tod_ms: int, duration_ms: int, start_weekday: int = 0
) -> Iterator[tuple[int, int]]:
    """Presence intervals ``[arrive, leave)`` in run time for a scripted person.

    Each day's visits are the script's, each end point moved by an independent uniform jitter in
    [-jitter, +jitter]. Two variates are drawn per visit per day whatever happens to the visit, so
    the stream's use does not depend on the run's length. A jittered visit that would start before
    the previous one ended starts when it ended; one left empty is skipped. The day before the
    start is included so a visit crossing midnight into the start is honoured.
    """
    return _one_at_a_time(
        _jittered(schedule, stream, start_tod_ms, duration_ms, start_weekday), duration_ms
    )


def _jittered(
    schedule: Scripted, stream: Stream, start_tod_ms: int, duration_ms: int, start_weekday: int
) -> Iterator[tuple[int, int]]:
    """Each day's visits on their days, jittered, as drawn (they may overlap or be empty)."""
    day = -1
    j = schedule.jitter_ms
    while True:
        base = day * DAY - start_tod_ms
        if base > duration_ms:
            return
        weekday = (start_weekday + day) % 7
        for visit in schedule.visits:
            a = base + visit.start_ms + round((2 * stream.uniform() - 1) * j)
            b = base + visit.end_ms + round((2 * stream.uniform() - 1) * j)
            if weekday in visit.days:  # drawn all the same: the stream's use is fixed
                yield a, b
        day += 1


def _one_at_a_time(spans: Iterable[tuple[int, int]], duration_ms: int) -> Iterator[tuple[int, int]]:
    """``spans`` (in order of start) kept within the run and one after another: a span that
    would start before the previous one ended starts when it ended, one left empty is skipped,
    and the first starting at the run's end ends them (nothing more is drawn)."""
    prev_end = 0
    for a, b in spans:
        a = max(a, prev_end, 0)
        if b > a:
            if a >= duration_ms:
                return
            yield a, b
            prev_end = b


def _rate_at(schedule: Poisson, tod_ms: int, weekday: int = 0) -> float:
    """Arrivals per hour at a time of day on a weekday (a window passing midnight belongs to
    the day it starts)."""
    for w in schedule.arrivals:
        if w.start_ms <= tod_ms < w.end_ms and weekday in w.days:
            return w.per_hour
        if w.start_ms <= tod_ms + DAY < w.end_ms and (weekday - 1) % 7 in w.days:
            return w.per_hour
    return 0.0


def poisson_intervals(
    schedule: Poisson, stream: Stream, start_tod_ms: int, duration_ms: int, start_weekday: int = 0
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
        days, tod = divmod(start_tod_ms + int(t), DAY)
        if u * peak < _rate_at(schedule, tod, (start_weekday + days) % 7):
            arrive = round(t)
            leave = arrive + schedule.stay.sample(stream)
            yield arrive, leave
            t = float(leave)


def blocked(
    person: Person, start: dt.datetime, away: Iterable[tuple[dt.date, dt.date]] = ()
) -> list[tuple[float, float]]:
    """The run-time spans ``[a, b)`` when ``person`` is not home at all: their ``away`` dates
    (midnight to midnight; and those of ``away``: their calendar's all-day events) and the time
    before ``from_date`` and after ``until_date``."""
    start_date = start.date()
    tod = time_of_day_ms(start)

    def at(day: dt.date) -> int:  # run time of that date's midnight
        return (day - start_date).days * DAY - tod

    spans = [(at(a), at(b) + DAY) for a, b in (*person.away, *away)]
    if person.from_date is not None:
        spans.append((float("-inf"), at(person.from_date)))
    if person.until_date is not None:
        spans.append((at(person.until_date) + DAY, float("inf")))
    merged: list[tuple[float, float]] = []
    for a, b in sorted(spans):
        if merged and a <= merged[-1][1]:
            merged[-1] = (merged[-1][0], max(merged[-1][1], b))
        else:
            merged.append((a, b))
    return merged


def _outside(
    spans: Iterable[tuple[int, int]], blocked: list[tuple[float, float]]
) -> Iterator[tuple[int, int]]:
    """``spans`` (increasing, disjoint) with the ``blocked`` time cut out of them."""
    for a, b in spans:
        for x, y in blocked:
            if y <= a or x >= b:
                continue
            if x > a:
                yield a, int(x)
            a = max(a, int(min(y, b)))
            if a >= b:
                break
        if a < b:
            yield a, b


def intervals(
    person: Person, stream: Stream, start: dt.datetime, duration_ms: int
) -> Iterator[tuple[int, int]]:
    """Presence intervals of any person, in run time, increasing and disjoint, for a run that
    starts at ``start`` (wall time: its weekday and time of day decide what each day holds)."""
    tod = time_of_day_ms(start)
    weekday = start.weekday()
    if isinstance(person.schedule, Scripted):
        spans = scripted_intervals(person.schedule, stream, tod, duration_ms, weekday)
    else:
        spans = poisson_intervals(person.schedule, stream, tod, duration_ms, weekday)
    away: tuple[tuple[dt.date, dt.date], ...] = ()
    if person.calendar is not None:  # D-29: dated visits besides the daily ones
        expanded = calendar.expand(
            person.calendar, start, start + dt.timedelta(milliseconds=duration_ms)
        )
        spans = _joined(spans, calendar.run_spans(expanded, start), duration_ms)
        away = expanded.away
    cut = blocked(person, start, away)
    return _outside(spans, cut) if cut else spans


def _joined(
    daily: Iterable[tuple[int, int]], dated: list[tuple[int, int]], duration_ms: int
) -> Iterator[tuple[int, int]]:
    """Daily and dated visits in one increasing, disjoint sequence within the run: a visit that
    would start before the previous one ended starts when it ended (as a jittered one does)."""
    return _one_at_a_time(heapq.merge(daily, dated), duration_ms)
