"""A person's iCalendar file as dated visits and days away, in the scenario's wall time (D-29).

``icalendar`` parses the file and ``recurring_ical_events`` expands it (RRULE, RDATE, EXDATE,
RECURRENCE-ID) over the span a run needs; nothing here expands a rule by hand. Times become the
wall time the simulated clock shows: a floating event is wall time as written; an event with a
TZID or in UTC is converted into the scenario's ``timezone`` (a zoned calendar needs one). The
clock shows wall time, so a daylight-saving change moves no event written in the zone and
lengthens no simulated day (an event written in UTC moves by the hour, as it does for the
household). An all-day event (DATE values) is a day away, its DTEND excluded (RFC 5545).

Expanding is done once per (calendar, span) before a run and cached: every run of a sweep or
a study on the same span reuses it.
"""

from __future__ import annotations

import datetime as dt
import functools
import re
import zoneinfo
from collections.abc import Callable
from typing import TYPE_CHECKING

import attrs

from minisim.model.config import Calendar

if TYPE_CHECKING:  # imported where a calendar is read
    import icalendar

__all__ = ["CalendarError", "Event", "Expanded", "expand", "parse", "zone"]

_MS = dt.timedelta(milliseconds=1)
#: Occurrences a calendar may have per day of the span it is expanded over: a household's day
#: has a few dozen visits at most, and a rule that repeats every second would otherwise be
#: expanded to millions (gigabytes) before any check could refuse it.
PER_DAY = 200


class CalendarError(ValueError):
    """A calendar that cannot be read or used; the message names the event and its times."""


@attrs.frozen
class Event:
    """One timed occurrence, in wall time: ``[start, end)``."""

    label: str
    start: dt.datetime
    end: dt.datetime
    uid: str = ""

    def text(self) -> str:
        end = self.end.strftime("%H:%M" if self.end.date() == self.start.date() else "%a %H:%M")
        return f"{self.label} {self.start:%a %Y-%m-%d %H:%M}-{end}"


@attrs.frozen
class Expanded:
    """A calendar over a span: its timed events (sorted by start), its all-day absences
    (inclusive date spans, sorted), and the events of the file with no occurrence in the span
    (their labels: a rule that expands to nothing there)."""

    events: tuple[Event, ...]
    away: tuple[tuple[dt.date, dt.date], ...]
    unused: tuple[str, ...] = ()


def zone(name: str) -> zoneinfo.ZoneInfo:
    """The IANA time zone ``name`` (ValueError, with a close name if there is one)."""
    try:
        return zoneinfo.ZoneInfo(name)
    except (zoneinfo.ZoneInfoNotFoundError, ValueError, TypeError):
        import difflib

        names = sorted(zoneinfo.available_timezones())
        same = [z for z in names if z.lower() == str(name).lower()]  # "utc", "europe/madrid"
        close = same or difflib.get_close_matches(name, names, n=1)
        hint = f': did you mean "{close[0]}"?' if close else ""
        raise ValueError(
            f'expected an IANA time zone name such as "Europe/Madrid", found "{name}"{hint}'
        ) from None


def parse(text: str) -> icalendar.Calendar:
    """The calendar in ``text``; a :class:`CalendarError` names the line the parser refused."""
    import icalendar

    if not text.lstrip("\ufeff \t\r\n").upper().startswith("BEGIN:VCALENDAR"):
        raise CalendarError("expected an iCalendar file, which starts with BEGIN:VCALENDAR")
    try:
        calendar = icalendar.Calendar.from_ical(text)
    except (ValueError, KeyError, IndexError) as exc:
        message = str(exc)
        if "components where exactly one is required" in message:  # it quotes the whole file
            message = (
                "expected one calendar, BEGIN:VCALENDAR ... END:VCALENDAR, each BEGIN: line "
                "closed by its END: line (is one missing?)"
            )
        raise CalendarError(_located(text, message.splitlines()[0][:300])) from None
    if getattr(calendar, "name", "") != "VCALENDAR":
        raise CalendarError("expected an iCalendar file (BEGIN:VCALENDAR ... END:VCALENDAR)")
    for component in calendar.walk():  # the parser is lenient: it keeps what it refused
        for prop, message in getattr(component, "errors", ()):
            where = f"{component.name} {prop}: " if prop else f"{component.name}: "
            raise CalendarError(_located(text, where + str(message), prop))
        if component.name == "VEVENT":
            if "DTSTART" not in component:
                raise CalendarError(_no_start(text, component))
            no_end = "DTEND" not in component and "DURATION" not in component
            if no_end and (slip := _misspelt(component, ("DTEND", "DURATION"))) is not None:
                raise CalendarError(_slip_at(text, component, slip))
            _check_times(text, component)
    return calendar


def _check_times(text: str, event) -> None:
    """Refuse what the expander would quietly reinterpret: a TZID that names no zone (the
    time would be read as floating) and an end before the start (it would be swapped)."""
    label = _label(event)
    times = {}
    for prop in ("DTSTART", "DTEND"):
        if prop not in event:
            continue
        value = event[prop]
        tzid = value.params.get("TZID")
        if tzid and isinstance(value.dt, dt.datetime) and value.dt.tzinfo is None:
            try:
                zone(tzid)
                hint = ""
            except ValueError as exc:
                hint = f" ({str(exc).split(', found ', 1)[0]}{_close(str(exc))})"
            message = (
                f'{label}: {prop}\'s time zone "{tzid}" is neither an IANA time zone nor defined '
                f"in the calendar (a VTIMEZONE){hint}"
            )
            raise CalendarError(_at_line(text, f"TZID={tzid}", message, prop=prop))
        times[prop] = value
    _check_frequency(label, event)
    if "DTEND" not in times:
        return
    start, end = times["DTSTART"].dt, times["DTEND"].dt
    comparable = type(start) is type(end) and (
        not isinstance(start, dt.datetime) or (start.tzinfo is None) == (end.tzinfo is None)
    )
    if comparable and end < start:
        written = times["DTEND"].to_ical().decode()
        raise CalendarError(
            _at_line(
                text,
                f":{written}",
                f"{label}: DTEND {written} is before DTSTART "
                f"{times['DTSTART'].to_ical().decode()}: expected an end after its start",
                prop="DTEND",
            )
        )


#: The seconds between a rule's occurrences, by FREQ, for the rules that can repeat faster
#: than :data:`PER_DAY` a day.
_STEP = {"SECONDLY": 1, "MINUTELY": 60, "HOURLY": 3600}


def _check_frequency(label: str, event) -> None:
    """Refuse a rule repeating more often than :data:`PER_DAY` a day, unless a small COUNT
    bounds it: the expander walks every occurrence from DTSTART on, so such a rule started
    long before a run would take minutes to reach it, before :func:`_occurrences` could
    count."""
    rule = event.get("RRULE")
    if rule is None:
        return
    for one in rule if isinstance(rule, list) else [rule]:
        freq = (one.get("FREQ") or [""])[0]
        step = _STEP.get(str(freq).upper())
        if step is None:
            continue
        interval = int((one.get("INTERVAL") or [1])[0])
        step *= interval
        count = (one.get("COUNT") or [None])[0]
        if step * PER_DAY < 86_400 and (count is None or int(count) > PER_DAY):
            raise CalendarError(
                f"{label}: RRULE FREQ={freq};INTERVAL={interval} repeats every {step} s, more "
                f"than {PER_DAY} times a day: a household's visits do not (a COUNT of at most "
                f"{PER_DAY} would bound it)"
            )


def _close(message: str) -> str:
    """The "did you mean" of :func:`zone`'s message, if it has one."""
    return message[message.index(": did you mean") :] if ": did you mean" in message else ""


def _at_line(text: str, needle: str, message: str, prop: str | None = None) -> str:
    """``message`` with the number of the first line holding ``needle`` (and starting with
    ``prop``, when given)."""
    return _at_first(
        text,
        message,
        lambda line: needle in line and (prop is None or line.upper().startswith(prop)),
    )


def _at_first(text: str, message: str, holds: Callable[[str], bool]) -> str:
    """``message`` prefixed with the number of the first line of ``text`` that ``holds``."""
    for number, line in enumerate(text.splitlines(), 1):
        if holds(line):
            return f"line {number}: {message}"
    return message


def _located(text: str, message: str, prop: str | None = None) -> str:
    """The parser's message, with the number of the line it quotes, or of the first line of
    property ``prop`` (when there is one)."""
    quoted = re.search(r"'([^']+)'", message)
    return _at_first(
        text,
        message,
        lambda line: (
            bool(quoted and quoted[1] in line)
            or bool(prop and line.upper().startswith((f"{prop}:", f"{prop};")))
        ),
    )


def _misspelt(component, wanted: tuple[str, ...]) -> tuple[str, str] | None:
    """(property found, the one of ``wanted`` it looks like): the parser keeps any name as an
    extension property, so a slip in DTSTART or DTEND is no error to it."""
    import difflib

    names = [str(k) for k in component if str(k) not in wanted]
    for want in wanted:
        close = difflib.get_close_matches(want, names, n=1, cutoff=0.7)
        if close:
            return close[0], want
    return None


def _slip_at(text: str, component, slip: tuple[str, str]) -> str:
    """The message of a misspelt property, at its line."""
    found, want = slip
    return _at_first(
        text,
        f"{_label(component)}: expected a {want}, found {found}: did you mean {want}?",
        lambda line: line.upper().startswith((f"{found}:", f"{found};")),
    )


def _no_start(text: str, component) -> str:
    """An event without DTSTART, located: at a property that looks like a misspelled one,
    else at the event's SUMMARY."""
    if (slip := _misspelt(component, ("DTSTART",))) is not None:
        return _slip_at(text, component, slip)
    summary = str(component.get("SUMMARY", ""))
    return _at_first(
        text,
        f"{_label(component)}: expected a DTSTART (the event's first time)",
        lambda line: bool(summary) and line.upper().startswith("SUMMARY") and summary in line,
    )


def _label(component) -> str:
    for key in ("SUMMARY", "UID"):
        if component.get(key):
            return f'"{component.get(key)}"'
    return "an event"


def _wall(value: dt.datetime, label: str, timezone: str | None) -> dt.datetime:
    """``value`` as the scenario's wall time (floating: as written)."""
    if value.tzinfo is None:
        return value
    if timezone is None:
        name = getattr(value.tzinfo, "key", None) or value.tzname() or "a time zone"
        hint = (
            f'add timezone = "{name}" to the scenario'
            if "/" in name
            else 'add the household\'s IANA time zone to the scenario (timezone = "Europe/Madrid")'
        )
        raise CalendarError(
            f"{label} at {value:%Y-%m-%d %H:%M} is in {name} and the scenario has no time "
            f"zone: {hint}, or write the calendar's times without a zone (floating)"
        )
    return value.astimezone(zone(timezone)).replace(tzinfo=None)


@functools.lru_cache(maxsize=64)
def expand(calendar: Calendar, first: dt.datetime, last: dt.datetime) -> Expanded:
    """The occurrences of ``calendar`` that meet ``[first, last)`` (wall times, the scenario's
    clock). Raises :class:`CalendarError` for an event that ends before it starts, lasts more
    than a day, or is zoned in a scenario without a time zone."""

    parsed = parse(calendar.text)
    # a day either side: a zone's offset may move an occurrence across the span's edge
    low, high = first - dt.timedelta(days=1), last + dt.timedelta(days=1)
    try:
        found = _occurrences(parsed, low, high)
    except CalendarError:
        raise
    except Exception as exc:  # the expander's errors have no common base class
        raise CalendarError(f"cannot expand the calendar: {exc}") from None
    events, away, met = [], [], set()
    for component in found:
        label = _label(component)
        met.add(str(component.get("UID", label)))
        try:
            start = component["DTSTART"].dt
            end = component["DTEND"].dt if "DTEND" in component else None
        except (KeyError, ValueError, TypeError) as exc:
            raise CalendarError(f"{label}: unreadable DTSTART or DTEND ({exc})") from None
        if not isinstance(start, dt.datetime):  # an all-day event: days away
            end = end if isinstance(end, dt.date) else start + dt.timedelta(days=1)
            if isinstance(end, dt.datetime) or end <= start:
                raise CalendarError(f"{label} on {start}: an all-day event needs a later DATE end")
            days = (start, end - dt.timedelta(days=1))
            if days[1] >= first.date() and days[0] <= last.date():
                away.append(days)
            continue
        if end is None:
            end = start  # RFC 5545: a DATE-TIME event without an end is an instant
        if not isinstance(end, dt.datetime):
            raise CalendarError(f"{label} at {start}: a timed event needs a DATE-TIME end")
        event = Event(
            label,
            _wall(start, label, calendar.timezone),
            _wall(end, label, calendar.timezone),
            str(component.get("UID", "")),
        )
        if event.end <= event.start:
            raise CalendarError(f"{event.text()}: expected an end after its start")
        if event.end - event.start > dt.timedelta(days=1):
            raise CalendarError(
                f"{event.text()}: lasts more than a day (a visit is at most 24 h; "
                "an all-day event, with DATE values, means a day away)"
            )
        if event.end > first and event.start < last:
            events.append(event)
    events.sort(key=lambda e: (e.start, e.end, e.label))
    unused = [
        _label(c)
        for c in parsed.walk("VEVENT")
        if "RECURRENCE-ID" not in c and str(c.get("UID", _label(c))) not in met
    ]
    return Expanded(tuple(events), tuple(sorted(set(away))), tuple(unused))


def _occurrences(parsed, low: dt.datetime, high: dt.datetime) -> list:
    """The occurrences that meet ``[low, high]``, drawn in order of start (lazily, so that a
    rule repeating every second is refused after :data:`PER_DAY` a day, not expanded first)."""
    import recurring_ical_events

    limit = PER_DAY * max(1, (high - low).days)
    found = []
    for component in recurring_ical_events.of(parsed).after(low):
        # as ``between`` reads ``high``: the start's wall time in its own zone
        start = component["DTSTART"].dt
        if not isinstance(start, dt.datetime):
            start = dt.datetime.combine(start, dt.time())
        start = start.replace(tzinfo=None)
        if start >= high:  # between() leaves out what starts at its end
            if start > high + dt.timedelta(days=2):  # drawn in absolute time: zones differ
                break
            continue
        found.append(component)
        if len(found) > limit:
            raise CalendarError(
                f"{_label(component)} and the rest: more than {limit:,} occurrences from "
                f"{low:%Y-%m-%d} to {high:%Y-%m-%d} (at most {PER_DAY} a day): a rule repeats "
                "too often (its RRULE's FREQ or INTERVAL)"
            )
    return found


def run_spans(expanded: Expanded, start: dt.datetime) -> list[tuple[int, int]]:
    """The events as run-time spans ``[a, b)`` in ms after ``start`` (increasing by start)."""
    return [((e.start - start) // _MS, (e.end - start) // _MS) for e in expanded.events]
