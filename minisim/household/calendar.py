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

import attrs

from minisim.model.config import Calendar

__all__ = ["CalendarError", "Event", "Expanded", "expand", "parse", "zone"]

_MS = dt.timedelta(milliseconds=1)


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

        close = difflib.get_close_matches(name, sorted(zoneinfo.available_timezones()), n=1)
        hint = f': did you mean "{close[0]}"?' if close else ""
        raise ValueError(
            f'expected an IANA time zone name such as "Europe/Madrid", found "{name}"{hint}'
        ) from None


def parse(text: str):  # -> icalendar.Calendar
    """The calendar in ``text``; a :class:`CalendarError` names the line the parser refused."""
    import icalendar

    if not text.lstrip("\ufeff \t\r\n").upper().startswith("BEGIN:VCALENDAR"):
        raise CalendarError("expected an iCalendar file, which starts with BEGIN:VCALENDAR")
    try:
        calendar = icalendar.Calendar.from_ical(text)
    except (ValueError, KeyError, IndexError) as exc:
        raise CalendarError(_located(text, str(exc))) from None
    if getattr(calendar, "name", "") != "VCALENDAR":
        raise CalendarError("expected an iCalendar file (BEGIN:VCALENDAR ... END:VCALENDAR)")
    for component in calendar.walk():  # the parser is lenient: it keeps what it refused
        for prop, message in getattr(component, "errors", ()):
            where = f"{component.name} {prop}: " if prop else f"{component.name}: "
            raise CalendarError(_located(text, where + str(message), prop))
        if component.name == "VEVENT" and "DTSTART" not in component:
            raise CalendarError(f"{_label(component)}: expected a DTSTART")
    return calendar


def _located(text: str, message: str, prop: str | None = None) -> str:
    """The parser's message, with the number of the line it quotes, or of the first line of
    property ``prop`` (when there is one)."""
    quoted = re.search(r"'([^']+)'", message)
    for number, line in enumerate(text.splitlines(), 1):
        if (quoted and quoted[1] in line) or (
            prop and line.upper().startswith((f"{prop}:", f"{prop};"))
        ):
            return f"line {number}: {message}"
    return message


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
    import recurring_ical_events

    parsed = parse(calendar.text)
    try:
        # a day either side: a zone's offset may move an occurrence across the span's edge
        found = recurring_ical_events.of(parsed).between(
            first - dt.timedelta(days=1), last + dt.timedelta(days=1)
        )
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


def run_spans(expanded: Expanded, start: dt.datetime) -> list[tuple[int, int]]:
    """The events as run-time spans ``[a, b)`` in ms after ``start`` (increasing by start)."""
    return [((e.start - start) // _MS, (e.end - start) // _MS) for e in expanded.events]
