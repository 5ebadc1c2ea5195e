"""Human-friendly times for scenario files: durations, times of day and daily intervals.

Simulated time is kept in integer milliseconds (docs/model.md D-1), so every parser here returns an
exact ``int`` number of ms and refuses what cannot be written as one (``"0.0001s"`` is 0.1 ms:
rounding it silently would make two spellings of "nearly the same" time differ by a tick).
Numbers are read as exact decimals, never through binary floats, so ``"0.2s"`` is 200 ms.
Pure functions, no dependencies beyond the standard library; errors are ``ValueError`` whose
message says what was expected, for :mod:`minisim.scenario` to pass on with the key path.
"""

from __future__ import annotations

import datetime as dt
import math
import re
from decimal import Decimal
from fractions import Fraction

SECOND = 1000
MINUTE = 60 * SECOND
HOUR = 60 * MINUTE
DAY = 24 * HOUR

#: Units of a duration string, largest first (the order compound strings must follow).
UNITS: dict[str, int] = {"w": 7 * DAY, "d": DAY, "h": HOUR, "m": MINUTE, "s": SECOND, "ms": 1}

#: Every accepted spelling of each unit (lower case only: "M" could be read as months).
UNIT_SPELLINGS: dict[str, tuple[str, ...]] = {
    "w": ("w", "wk", "wks", "week", "weeks"),
    "d": ("d", "day", "days"),
    "h": ("h", "hr", "hrs", "hour", "hours"),
    "m": ("m", "min", "mins", "minute", "minutes"),
    "s": ("s", "sec", "secs", "second", "seconds"),
    "ms": ("ms",),
}

DURATION_HELP = (
    'a duration: a string such as "250ms", "0.2s", "10 min", "1h30m" or "2 days" (units ms, '
    "s/sec/second, m/min/minute, h/hr/hour, d/day, w/week, or their plurals), or a number of "
    "seconds"
)
TIME_OF_DAY_HELP = 'a time of day "HH:MM" (or "HH:MM:SS"), 00:00 to 23:59'
INTERVAL_HELP = 'a daily interval "HH:MM-HH:MM" such as "08:15-09:00" or "22:30-06:45"'

_CANONICAL = {
    spelling: unit for unit, spellings in UNIT_SPELLINGS.items() for spelling in spellings
}
# Longest spellings first, and a unit may not run into letters, so that "250ms" is not read as
# 250 minutes followed by garbage and "5 mins" is not 5 m followed by "ins".
_UNIT = "|".join(sorted(_CANONICAL, key=len, reverse=True))
_COMPONENT = re.compile(rf"\s*(\d+(?:\.\d+)?|\.\d+)\s*({_UNIT})(?![A-Za-z])")
_TIME_OF_DAY = re.compile(r"(\d{1,2}):(\d{2})(?::(\d{2}))?")


def _whole_ms(amount: Fraction, shown: str) -> int:
    if amount.denominator != 1:
        raise ValueError(
            f"{shown} is {float(amount):g} ms: simulated time is kept in whole milliseconds "
            "(D-1), so a duration must be a multiple of 1 ms"
        )
    return int(amount)


def is_bare_number(text: str) -> bool:
    """Whether ``text`` is a number with no unit ("90", " 0.5 "): a duration's commonest slip."""
    return re.fullmatch(r"\s*(\d+(\.\d+)?|\.\d+)\s*", text) is not None


def _unit_hint(text: str) -> str:
    # "90" in quotes is the commonest slip: say so rather than only repeating the format.
    if is_bare_number(text):
        return f' (a unit is missing: "{text.strip()}s"? a bare number of seconds has no quotes)'
    import difflib

    words = re.findall(r"[a-z]+", text.lower())
    for word in words:  # "1 wek", "2 hrz": the closest spelling of a unit
        if word not in _CANONICAL:
            close = difflib.get_close_matches(word, list(_CANONICAL), n=1, cutoff=0.6)
            if close:
                return f' ("{word}" is no unit: did you mean "{close[0]}"?)'
    return ""


def _parse_duration_text(text: str) -> int:
    shown = f'"{text}"'
    pos, total, last_rank = 0, Fraction(0), -1
    stripped = text.rstrip().lower()  # "2 Days", "10 MIN": units in any case
    if stripped.lstrip().startswith("-"):
        raise ValueError(f"expected a duration that is not negative, found {shown}")
    while pos < len(stripped):
        match = _COMPONENT.match(stripped, pos)
        if match is None:
            raise ValueError(f"expected {DURATION_HELP}, found {shown}{_unit_hint(text)}")
        number, spelling = match.groups()
        unit = _CANONICAL[spelling]
        rank = list(UNITS).index(unit)
        if rank <= last_rank:
            raise ValueError(
                f"expected {DURATION_HELP}, found {shown}: "
                "in a compound duration each unit appears once, largest first"
            )
        total += Fraction(Decimal(number)) * UNITS[unit]
        pos, last_rank = match.end(), rank
    if last_rank < 0:
        raise ValueError(f"expected {DURATION_HELP}, found {shown}")
    return _whole_ms(total, shown)


def parse_duration(value: object) -> int:
    """Milliseconds of a duration string (``"1h30m"``, ``"10 min"``) or of a number of seconds
    (``0.2``).

    A string is one or more parts, each a decimal number (``90``, ``0.5``, ``.5``) and a unit
    spelled as in :data:`UNIT_SPELLINGS`, with optional spaces between number and unit and
    between parts; units from the largest down, each at most once (``"1 h 30 min"``).

    Negative durations are refused (none of a scenario's lengths can be negative); zero is
    accepted here and rejected by callers that need a length.
    """
    if isinstance(value, str):
        return _parse_duration_text(value)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"expected {DURATION_HELP}, found {value!r}")
    if isinstance(value, int) and value > 10**12:  # 30,000 years of seconds: no run is longer
        raise ValueError(f"expected {DURATION_HELP}, found an integer of {len(str(value))} digits")
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"expected {DURATION_HELP} (finite, not negative), found {value!r}")
    # repr() of a float is the shortest decimal that reads back as it: 0.2 -> "0.2" -> 200 ms.
    return _whole_ms(Fraction(Decimal(repr(value))) * SECOND, f"{value!r} s")


def parse_time_of_day(text: object) -> int:
    """Milliseconds after midnight of ``"HH:MM"`` or ``"HH:MM:SS"``.

    A one-digit hour (``"7:05"``) is accepted since it cannot be misread; minutes and seconds need
    two digits. ``"24:00"`` is refused: every time of day is in [00:00, 24:00), and an interval
    ending at midnight is written ``"22:00-00:00"``.
    """
    if not isinstance(text, str):
        raise ValueError(f"expected {TIME_OF_DAY_HELP}, found {text!r}")
    match = _TIME_OF_DAY.fullmatch(text.strip())
    if match is None:
        raise ValueError(f'expected {TIME_OF_DAY_HELP}, found "{text}"')
    hours, minutes, seconds = (int(g) if g else 0 for g in match.groups())
    if hours == 24 and minutes == 0 and seconds == 0:
        raise ValueError(
            'expected a time of day before 24:00, found "24:00": write midnight as 00:00 '
            '(an interval ending at midnight is "22:00-00:00")'
        )
    if hours > 23 or minutes > 59 or seconds > 59:
        raise ValueError(f'expected {TIME_OF_DAY_HELP}, found "{text}" (out of range)')
    return hours * HOUR + minutes * MINUTE + seconds * SECOND


def parse_interval(text: object) -> tuple[int, int]:
    """``(start_ms, end_ms)`` of a daily ``"HH:MM-HH:MM"`` interval, ``end > start``.

    An interval crossing midnight ends on the next day (``end_ms`` past 24 h), so the pair is
    always a plain half-open range; a zero-length interval is an error (start == end is more
    likely a typo than "all day", and a whole-day presence needs no interval at all).
    """
    if not isinstance(text, str):
        raise ValueError(f"expected {INTERVAL_HELP}, found {text!r}")
    parts = text.split("-")
    if len(parts) != 2:
        raise ValueError(f'expected {INTERVAL_HELP}, found "{text}"')
    try:
        start, end = (parse_time_of_day(p) for p in parts)
    except ValueError as err:
        raise ValueError(f'in interval "{text}": {err}') from None
    if end == start:
        raise ValueError(f'expected {INTERVAL_HELP}, found "{text}", which has zero length')
    return start, end + DAY if end < start else end


def format_time_of_day(ms: int) -> str:
    """``"HH:MM"`` (or ``"HH:MM:SS"``) of a time after midnight, taken modulo a day."""
    ms %= DAY
    hours, rest = divmod(ms, HOUR)
    minutes, rest = divmod(rest, MINUTE)
    seconds = rest // SECOND
    return f"{hours:02d}:{minutes:02d}" + (f":{seconds:02d}" if seconds else "")


def format_duration(ms: int) -> str:
    """A readable duration such as ``"1h 30m"``, ``"2.5s"`` or ``"250ms"``.

    Exact (no rounding), so :func:`parse_duration` reads it back to the same ``ms``.
    """
    if ms < 0:
        return "-" + format_duration(-ms)
    days, rest = divmod(ms, DAY)
    hours, rest = divmod(rest, HOUR)
    minutes, rest = divmod(rest, MINUTE)
    parts = [f"{n}{u}" for n, u in ((days, "d"), (hours, "h"), (minutes, "m")) if n]
    if rest and rest < SECOND:
        parts.append(f"{rest}ms")
    elif rest:
        seconds, millis = divmod(rest, SECOND)
        parts.append(f"{seconds}.{millis:03d}".rstrip("0").rstrip(".") + "s")
    return " ".join(parts) or "0s"


#: The days of the week, Monday first (``datetime.date.weekday()``'s numbering).
WEEKDAYS = ("mon", "tue", "wed", "thu", "fri", "sat", "sun")
#: Every day: what a visit or an arrival window without ``days`` applies to.
ALL_DAYS = frozenset(range(7))
_DAY_SETS = {
    "daily": ALL_DAYS,
    "weekdays": frozenset(range(5)),
    "weekends": frozenset({5, 6}),
}
DAYS_HELP = (
    '"daily", "weekdays", "weekends", a day ("mon" ... "sun"), a range ("mon-fri", "fri-mon" '
    'wraps) or a comma list ("mon,wed,fri")'
)


_DAY_NAMES = ("monday", "tuesday", "wednesday", "thursday", "friday", "saturday", "sunday")


def _weekday(word: str, text: str) -> int:
    name = word.strip().lower()
    if name in WEEKDAYS:
        return WEEKDAYS.index(name)
    if name in _DAY_NAMES:
        return _DAY_NAMES.index(name)
    import difflib

    close = difflib.get_close_matches(name, [*_DAY_SETS, *_DAY_NAMES, *WEEKDAYS], n=1)
    hint = f': did you mean "{close[0]}"?' if close else ""
    raise ValueError(f'expected {DAYS_HELP}, found "{text}" ("{word.strip()}" is no day{hint})')


def parse_days(text: object) -> frozenset[int]:
    """The weekdays (0 = Monday) a ``days`` value names (:data:`DAYS_HELP`)."""
    if not isinstance(text, str) or not text.strip():
        raise ValueError(f"expected {DAYS_HELP}, found {text!r}")
    out: set[int] = set()
    for part in text.split(","):
        word = part.strip().lower()
        if word in _DAY_SETS:
            out |= _DAY_SETS[word]
        elif "-" in word:
            first, _, last = word.partition("-")
            a, b = _weekday(first, text), _weekday(last, text)
            out |= {(a + k) % 7 for k in range((b - a) % 7 + 1)}
        else:
            out.add(_weekday(word, text))
    return frozenset(out)


def format_days(days: frozenset[int]) -> str:
    """``days`` as a comma list of day names (``"daily"`` for every day)."""
    return "daily" if days == ALL_DAYS else ",".join(WEEKDAYS[d] for d in sorted(days))


def parse_date_span(text: object) -> tuple[dt.date, dt.date]:
    """``(first, last)`` of ``"YYYY-MM-DD"`` or an inclusive range ``"YYYY-MM-DD..YYYY-MM-DD"``."""
    if not isinstance(text, str):
        raise ValueError(
            f'expected a date "2020-09-16" or a range "2020-09-20..2020-09-22", found {text!r}'
        )
    first, sep, last = text.partition("..")
    try:
        a = dt.date.fromisoformat(first.strip())
        b = dt.date.fromisoformat(last.strip()) if sep else a
    except ValueError:
        raise ValueError(
            f'expected a date "2020-09-16" or a range "2020-09-20..2020-09-22", found "{text}"'
        ) from None
    if b < a:
        raise ValueError(
            f'expected a range whose last date is not before its first, found "{text}"'
        )
    return a, b


def time_of_day_ms(t: dt.datetime) -> int:
    """Milliseconds after midnight of a wall-clock time (a run's start, say)."""
    return (t - dt.datetime.combine(t.date(), dt.time(), t.tzinfo)) // dt.timedelta(milliseconds=1)
