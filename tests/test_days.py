"""Every ``days`` spelling (D-26) against Python's own calendar: over 28 days from a start
that is not a Monday, a visit happens on exactly the dates whose weekday the spelling names."""

from __future__ import annotations

import calendar
import datetime as dt

import pytest

from minisim.household.people import intervals
from minisim.rng import Streams
from minisim.scenario import parse_scenario

MON, TUE, WED, THU, FRI, SAT, SUN = range(7)
#: spelling -> the weekdays it means, written out by hand (calendar.MONDAY == 0 ...)
SPELLINGS = {
    "daily": {MON, TUE, WED, THU, FRI, SAT, SUN},
    "weekdays": {MON, TUE, WED, THU, FRI},
    "weekends": {SAT, SUN},
    "mon": {MON},
    "tue": {TUE},
    "wed": {WED},
    "thu": {THU},
    "fri": {FRI},
    "sat": {SAT},
    "sun": {SUN},
    "monday": {MON},
    "Sunday": {SUN},
    "mon-fri": {MON, TUE, WED, THU, FRI},
    "tue-thu": {TUE, WED, THU},
    "fri-mon": {FRI, SAT, SUN, MON},
    "sun-sun": {SUN},
    "sat-tue": {SAT, SUN, MON, TUE},
    "mon,wed,fri": {MON, WED, FRI},
    "weekends,wed": {SAT, SUN, WED},
    "mon-tue, fri": {MON, TUE, FRI},
}
START = dt.datetime(2021, 2, 17, 6, 0)  # a Wednesday, in a month with a leap-free February


@pytest.mark.parametrize("spelling", sorted(SPELLINGS))
def test_a_spelling_selects_the_weekdays_pythons_calendar_gives(spelling):
    scenario = parse_scenario(
        f'start = "{START.isoformat()}"\nduration = "28d"\n[[person]]\nname = "Ana"\n'
        f'visits = [{{ at = "12:00-13:00", days = "{spelling}" }}]\n',
        "days.toml",
    )
    (ana,) = scenario.people
    spans = intervals(ana, Streams(0).person("Ana"), scenario.start, scenario.duration_ms)
    visited = {(START + dt.timedelta(milliseconds=a)).date() for a, _ in spans}
    days = [START.date() + dt.timedelta(days=k) for k in range(28)]
    expected = {d for d in days if calendar.weekday(d.year, d.month, d.day) in SPELLINGS[spelling]}
    assert visited == expected
    assert len(expected) == 4 * len(SPELLINGS[spelling])  # every weekday four times in 28 days
