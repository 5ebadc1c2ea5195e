"""Durations, times of day and daily intervals as written in scenario files (minisim.units)."""

from __future__ import annotations

import re
from decimal import Decimal
from fractions import Fraction

import pytest
from hypothesis import given
from hypothesis import strategies as st

from minisim.units import (
    DAY,
    HOUR,
    MINUTE,
    SECOND,
    UNIT_SPELLINGS,
    UNITS,
    format_duration,
    format_time_of_day,
    parse_duration,
    parse_interval,
    parse_time_of_day,
)


@pytest.mark.parametrize(
    ("text", "ms"),
    [
        ("250ms", 250),
        ("90s", 90 * SECOND),
        ("0.2s", 200),
        ("30m", 30 * MINUTE),
        ("12h", 12 * HOUR),
        ("5d", 5 * DAY),
        ("1h30m", 90 * MINUTE),
        ("1h 30m", 90 * MINUTE),
        ("2 Days", 2 * DAY),  # units in any case
        ("5 Minutes", 5 * MINUTE),
        ("10 MIN", 10 * MINUTE),
        ("1d 2h 3m 4s 5ms", DAY + 2 * HOUR + 3 * MINUTE + 4 * SECOND + 5),
        (" 2 s ", 2 * SECOND),
        ("1.5h", 90 * MINUTE),
        (".5s", 500),
        ("0s", 0),
        (90, 90 * SECOND),
        (0.2, 200),
        (1.5, 1500),
        (0, 0),
    ],
)
def test_parse_duration(text: object, ms: int) -> None:
    assert parse_duration(text) == ms


@pytest.mark.parametrize(
    ("value", "expected"),
    [
        ("0.0001s", "whole milliseconds"),  # 0.1 ms cannot be simulated time (D-1)
        ("1.5ms", "whole milliseconds"),
        (0.0001, "whole milliseconds"),
        ("90", "unit is missing"),
        ("", "expected a duration"),
        ("abc", "expected a duration"),
        ("5 fortnights", "expected a duration"),
        ("10 minn", "expected a duration"),
        ("1 wek", 'is no unit: did you mean "week"'),
        ("5 minuts", 'is no unit: did you mean "minutes"'),
        ("1 h, 30 min", "expected a duration"),  # no commas
        ("1 hour and 30 minutes", "expected a duration"),
        ("30 min 1 h", "largest first"),
        ("1 min 1m", "largest first"),
        ("2 hours 1hr", "largest first"),
        ("30m1h", "largest first"),
        ("1m1m", "largest first"),
        ("-5s", "expected a duration that is not negative"),
        (" -1h30m", "not negative"),
        (-1, "not negative"),
        (float("nan"), "finite"),
        (float("inf"), "finite"),
        (True, "expected a duration"),  # a boolean is not a number of seconds
        (None, "expected a duration"),
        ([1], "expected a duration"),
    ],
)
def test_parse_duration_rejects(value: object, expected: str) -> None:
    with pytest.raises(ValueError, match=expected):
        parse_duration(value)


@pytest.mark.parametrize(
    ("text", "ms"),
    [
        ("10 min", 10 * MINUTE),  # the spelling issue 10 found rejected
        ("20 s", 20 * SECOND),
        ("1 sec", SECOND),
        ("2 secs", 2 * SECOND),
        ("1 second", SECOND),
        ("1.5 seconds", 1500),
        ("5 mins", 5 * MINUTE),
        ("1 minute", MINUTE),
        ("90 minutes", 90 * MINUTE),
        ("2 hr", 2 * HOUR),
        ("2 hrs", 2 * HOUR),
        ("1 hour", HOUR),
        ("12 hours", 12 * HOUR),
        ("1 day", DAY),
        ("5 days", 5 * DAY),
        ("250 ms", 250),
        ("1 h 30 min", 90 * MINUTE),
        ("1hr30mins", 90 * MINUTE),
        ("1 hour 30 minutes", 90 * MINUTE),
        ("2 days 3 hours 4 minutes 5 seconds 6 ms", 2 * DAY + 3 * HOUR + 4 * MINUTE + 5006),
        ("1h 30min 15sec", HOUR + 30 * MINUTE + 15 * SECOND),
        ("2w", 14 * DAY),
        ("1 week", 7 * DAY),
        ("2 weeks 3 days", 17 * DAY),
        ("1wk2d", 9 * DAY),
    ],
)
def test_parse_duration_common_spellings(text: str, ms: int) -> None:
    assert parse_duration(text) == ms


def test_every_spelling_means_its_unit() -> None:
    assert set(UNIT_SPELLINGS) == set(UNITS)
    for unit, spellings in UNIT_SPELLINGS.items():
        for spelling in spellings:
            assert (
                parse_duration(f"3{spelling}") == parse_duration(f"3 {spelling}") == 3 * UNITS[unit]
            )


_OLD_COMPONENT = re.compile(r"\s*(\d+(?:\.\d+)?|\.\d+)\s*(ms|d|h|m|s)")


def _old_parse(text: str) -> int | None:
    """The grammar before common spellings were accepted (commit d4dca92), as a reference:
    the ms of ``text``, or None where it was rejected."""
    pos, total, last = 0, Fraction(0), -1
    stripped = text.rstrip()
    while pos < len(stripped):
        match = _OLD_COMPONENT.match(stripped, pos)
        if match is None:
            return None
        rank = list(UNITS).index(match.group(2))
        if rank <= last:
            return None
        total += Fraction(Decimal(match.group(1))) * UNITS[match.group(2)]
        pos, last = match.end(), rank
    if last < 0 or total.denominator != 1:
        return None
    return int(total)


@given(st.text(alphabet="0123456789. dhms", max_size=14))
def test_what_was_accepted_keeps_its_meaning(text: str) -> None:
    old = _old_parse(text)
    if old is not None:
        assert parse_duration(text) == old


@given(st.integers(min_value=0, max_value=10**13))
def test_format_duration_round_trips(ms: int) -> None:
    assert parse_duration(format_duration(ms)) == ms


@pytest.mark.slow
@given(
    st.lists(st.integers(min_value=0, max_value=999), min_size=5, max_size=5),
    st.lists(st.booleans(), min_size=5, max_size=5),
    st.sampled_from(["", " "]),
)
def test_compound_durations_add_up(amounts: list[int], used: list[bool], sep: str) -> None:
    units = [("d", DAY), ("h", HOUR), ("m", MINUTE), ("s", SECOND), ("ms", 1)]
    parts = [(n, u, size) for n, (u, size), keep in zip(amounts, units, used, strict=True) if keep]
    if not parts:
        parts = [(amounts[0], "s", SECOND)]
    text = sep.join(f"{n}{u}" for n, u, _ in parts)
    assert parse_duration(text) == sum(n * size for n, _, size in parts)


@given(st.integers(min_value=0, max_value=10**12))
def test_decimal_seconds_are_exact(ms: int) -> None:
    assert parse_duration(f"{ms // 1000}.{ms % 1000:03d}s") == ms
    assert parse_duration(ms / 1000) == ms  # a TOML float of seconds, read exactly


def test_format_duration_examples() -> None:
    assert format_duration(90 * MINUTE) == "1h 30m"
    assert format_duration(2500) == "2.5s"
    assert format_duration(250) == "250ms"
    assert format_duration(0) == "0s"
    assert format_duration(5 * DAY) == "5d"
    assert format_duration(-2 * SECOND) == "-2s"


@pytest.mark.parametrize(
    ("text", "ms"),
    [
        ("08:30", 8 * HOUR + 30 * MINUTE),
        ("00:00", 0),
        ("7:05", 7 * HOUR + 5 * MINUTE),  # a one-digit hour is accepted
        ("23:59:59", DAY - SECOND),
    ],
)
def test_parse_time_of_day(text: str, ms: int) -> None:
    assert parse_time_of_day(text) == ms


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("24:00", "00:00"),  # midnight is 00:00; the message says how to end at midnight
        ("25:00", "out of range"),
        ("08:60", "out of range"),
        ("8:5", "HH:MM"),
        ("8h", "HH:MM"),
        (830, "HH:MM"),
    ],
)
def test_parse_time_of_day_rejects(text: object, expected: str) -> None:
    with pytest.raises(ValueError, match=expected):
        parse_time_of_day(text)


@given(st.integers(min_value=0, max_value=DAY // SECOND - 1))
def test_time_of_day_round_trips(seconds: int) -> None:
    ms = seconds * SECOND
    assert parse_time_of_day(format_time_of_day(ms)) == ms


def test_parse_interval() -> None:
    assert parse_interval("08:15-09:00") == (8 * HOUR + 15 * MINUTE, 9 * HOUR)
    assert parse_interval("22:30-06:45") == (22 * HOUR + 30 * MINUTE, DAY + 6 * HOUR + 45 * MINUTE)
    assert parse_interval("22:00-00:00") == (22 * HOUR, DAY)
    assert parse_interval(" 08:00 - 09:00 ") == (8 * HOUR, 9 * HOUR)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("08:00-08:00", "zero length"),
        ("08:00", "HH:MM-HH:MM"),
        ("08:00-09:00-10:00", "HH:MM-HH:MM"),
        ("08:00-24:00", "00:00"),
        ("8-9", "HH:MM"),
        (["08:00", "09:00"], "HH:MM-HH:MM"),
    ],
)
def test_parse_interval_rejects(text: object, expected: str) -> None:
    with pytest.raises(ValueError, match=expected):
        parse_interval(text)


@given(st.integers(0, DAY // MINUTE - 1), st.integers(0, DAY // MINUTE - 1))
def test_intervals_are_forward_and_shorter_than_a_day(a: int, b: int) -> None:
    text = f"{format_time_of_day(a * MINUTE)}-{format_time_of_day(b * MINUTE)}"
    if a == b:
        with pytest.raises(ValueError):
            parse_interval(text)
        return
    start, end = parse_interval(text)
    assert start == a * MINUTE
    assert 0 < end - start < DAY
    assert end % DAY == b * MINUTE
