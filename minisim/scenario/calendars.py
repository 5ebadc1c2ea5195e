"""``[[person]] calendar = "ana.ics"`` and the scenario's ``timezone`` (D-29): reading a
person's calendar, then the checks that need the run's span (events the scenario cannot take,
visits that overlap once expanded) and the warnings (a calendar with nothing in the run, away
dates outside it)."""

from __future__ import annotations

import datetime as dt
import typing
from pathlib import Path

import attrs

from minisim.household import calendar as ical
from minisim.model.config import Calendar, Person, Scenario, Scripted
from minisim.scenario.checker import BAD, Checker, found
from minisim.textfile import TextFileError, read_text

__all__ = ["check", "read"]

#: Overlaps reported per person (the rest are counted).
SHOWN = 3


def read(ck: Checker, raw: object, key: str) -> typing.Any:
    """The calendar file ``raw`` names, relative to the scenario file that holds ``key``."""
    if not isinstance(raw, str) or not raw.strip():
        ck.error(key, f'expected the path of an iCalendar file, e.g. "ana.ics", found {found(raw)}')
        return BAD
    path = Path(ck.source_of(key)).parent / raw
    try:
        text = read_text(path)
    except TextFileError as exc:
        ck.error(
            key,
            f'cannot read "{raw}" ({path}): {exc} (a calendar\'s path is relative to the scenario '
            "file that names it)",
        )
        return BAD
    try:
        ical.parse(text)
    except ical.CalendarError as exc:
        ck.error(key, f"{raw}: {exc}")
        return BAD
    return Calendar(text=text, path=raw)


def _in_own_run(
    calendar: Calendar, expanded: ical.Expanded, own: tuple[dt.datetime, dt.datetime] | None
) -> tuple[bool, list[str]]:
    """Whether the calendar is empty over the file's own run (``own``) as over this one, and
    the events with no occurrence in either: a run made shorter than the file's warns only of
    what the file's own run has too (the run's alone when there is no ``own``)."""
    empty = not expanded.events and not expanded.away
    if own is None:
        return empty, list(expanded.unused)
    try:
        theirs = ical.expand(calendar, *own)
    except ical.CalendarError:
        return empty, list(expanded.unused)
    return (
        empty and not theirs.events and not theirs.away,
        [name for name in expanded.unused if name in theirs.unused],
    )


def check(ck: Checker, scenario: Scenario) -> Scenario:
    """``scenario`` with each calendar given the scenario's time zone and checked over the run's
    span (errors to ``ck``), and the warnings of its people's dates. A household that starts
    by seed (D-30) lives any of seven spans: they are checked together, from the first start
    to the last end."""
    start = scenario.start
    later = dt.timedelta(days=6 if scenario.start_day == "by_seed" else 0)
    end = start + later + dt.timedelta(milliseconds=scenario.duration_ms)
    runs = "every seed's run" if later else "the run"
    own = ck.own_span  # the file's own run, when an option only shortened or lengthened it

    def outside(first: dt.date, last: dt.date) -> bool:
        spans = [(start, end)] + ([own] if own is not None else [])
        return all(last < a.date() or first > b.date() for a, b in spans)

    people, warnings = [], list(scenario.warnings)
    for i, person in enumerate(scenario.people):
        who = f'person "{person.name}"'
        for first, last in person.away:
            if outside(first, last):
                span = str(first) if first == last else f"{first}..{last}"
                warnings.append(
                    f"{who}: away {span} is outside {runs} ({start:%Y-%m-%d} to {end:%Y-%m-%d})"
                )
        if person.calendar is not None:
            zoned = attrs.evolve(person.calendar, timezone=scenario.timezone)
            person = attrs.evolve(person, calendar=zoned)
            try:
                expanded = ical.expand(zoned, start, end)
            except ical.CalendarError as exc:
                ck.error(f"person[{i}].calendar", f"{zoned.path}: {exc}")
            else:
                span = f"between {start:%Y-%m-%d %H:%M} and {end:%Y-%m-%d %H:%M}"
                empty, unused = _in_own_run(zoned, expanded, own)
                if empty:
                    warnings.append(f"{who}: calendar {zoned.path} has no event {span}")
                elif unused:
                    names = ", ".join(unused)
                    warnings.append(
                        f"{who}: calendar {zoned.path}: {names} "
                        f"{'has' if len(unused) == 1 else 'have'} no occurrence {span}"
                    )
                _overlaps(ck, f"person[{i}].calendar", zoned.path, person, expanded, start, end)
        people.append(person)
    return attrs.evolve(scenario, people=tuple(people), warnings=tuple(warnings))


def _daily(person: Person, start: dt.datetime, end: dt.datetime) -> list[ical.Event]:
    """The person's daily visits (as written, without jitter) that meet ``[start, end)``."""
    schedule = person.schedule
    if not isinstance(schedule, Scripted):
        return []
    out = []
    day = start.date() - dt.timedelta(days=1)
    while day <= end.date():
        midnight = dt.datetime.combine(day, dt.time())
        for n, visit in enumerate(schedule.visits):
            if day.weekday() in visit.days:
                a = midnight + dt.timedelta(milliseconds=visit.start_ms)
                b = midnight + dt.timedelta(milliseconds=visit.end_ms)
                if b > start and a < end:
                    out.append(ical.Event(f"visits[{n}]", a, b))
        day += dt.timedelta(days=1)
    return out


def _overlaps(
    ck: Checker,
    key: str,
    name: str,
    person: Person,
    expanded: ical.Expanded,
    start: dt.datetime,
    end: dt.datetime,
) -> None:
    """Report the calendar's events that overlap another event or a daily visit."""
    events = sorted(
        [*((e, True) for e in expanded.events), *((e, False) for e in _daily(person, start, end))],
        key=lambda x: (x[0].start, x[0].end),
    )
    clashes = []
    latest: tuple[ical.Event, bool] | None = None
    for event, dated in events:
        if latest is not None and event.start < latest[0].end and (dated or latest[1]):
            clashes.append((latest[0], event))
        if latest is None or event.end > latest[0].end:
            latest = (event, dated)
    if clashes:
        shown = "; ".join(f"{a.text()} overlaps {b.text()}" for a, b in clashes[:SHOWN])
        more = f" (and {len(clashes) - SHOWN} more)" if len(clashes) > SHOWN else ""
        ck.error(key, f"{name}: expected visits that do not overlap, found {shown}{more}")
