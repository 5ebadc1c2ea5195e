"""People and perception in scenario files: scripted visits and Poisson arrivals, weekdays and
dates, a person's own perception, perception by the time of day, and their errors located."""

from __future__ import annotations

import attrs
import pytest
from scenario_helpers import issues, parse

from minisim.model import config
from minisim.model.config import Perception, Poisson, Scripted, Uniform
from minisim.units import DAY, HOUR, MINUTE, SECOND


def test_a_person_may_carry_how_well_the_detector_sees_them() -> None:
    loaded = parse(
        '[[person]]\nname = "Ana"\nvisits = ["08:00-09:00"]\n'
        'perception = { miss_rate = 0.1, miss_length = "5s" }\n'
        '[[person]]\nname = "Ben"\nvisits = ["08:00-09:00"]\nperception = { miss_rate = 0.2 }\n'
        '[[person]]\nname = "Eva"\nvisits = ["08:00-09:00"]\n'
    )
    ana, ben, eva = loaded.people
    assert ana.perception == (0.1, 5 * SECOND) and ben.perception == (0.2, 3 * SECOND)
    assert eva.perception is None


def test_people_by_weekday_and_date() -> None:
    import datetime as dt

    loaded = parse(
        '[[person]]\nname = "Ana"\n'
        'visits = ["08:00-09:00", { at = "18:00-19:00", days = "mon-fri" }, '
        '{ at = "18:00-23:00", days = "sat,sun" }]\n'
        'away = ["2020-09-16", "2020-09-20..2020-09-22"]\nfrom = "2020-09-15"\n'
        'until = "2020-10-01"\n'
        '[[person]]\nname = "Luis"\n'
        'arrivals = [{ between = "10:00-12:00", per_hour = 1, days = "fri-mon" }]\n'
    )
    ana, luis = loaded.people
    assert [v.days for v in ana.schedule.visits] == [
        frozenset(range(7)),
        frozenset(range(5)),
        frozenset({5, 6}),
    ]
    assert ana.away == (
        (dt.date(2020, 9, 16), dt.date(2020, 9, 16)),
        (dt.date(2020, 9, 20), dt.date(2020, 9, 22)),
    )
    assert (ana.from_date, ana.until_date) == (dt.date(2020, 9, 15), dt.date(2020, 10, 1))
    assert luis.schedule.arrivals[0].days == frozenset({4, 5, 6, 0})


@pytest.mark.parametrize(
    ("text", "key", "says"),
    [
        (
            'visits = [{ at = "18:00-19:00", days = "funday" }]',
            "person[0].visits[0].days",
            "no day",
        ),
        (
            'visits = [{ at = "18:00-19:00", days = "weekday" }]',
            "person[0].visits[0].days",
            'no day: did you mean "weekdays"?',
        ),
        ('visits = [{ days = "mon" }]', "person[0].visits[0]", "missing at"),
        ('visits = [{ at = "18:00-19:00", when = "mon" }]', "person[0].visits[0].when", "unknown"),
        ('visits = ["08:00-09:00"]\naway = ["2020-13-01"]', "person[0].away[0]", "a date"),
        ('visits = ["08:00-09:00"]\naway = "2020-09-16"', "person[0].away", "an array"),
        (
            'visits = ["08:00-09:00"]\nfrom = "2020-09-20"\nuntil = "2020-09-19"',
            "person[0].until",
            "on or after from",
        ),
        ('visits = ["08:00-09:00"]\nfrom = "2020-09-20..2020-09-21"', "person[0].from", "one date"),
        (
            'visits = ["08:00-09:00"]\nperception = { miss_length = "5s" }',
            "person[0].perception",
            "missing miss_rate",
        ),
        (
            'visits = ["08:00-09:00"]\nperception = { miss_rate = 8 }',
            "person[0].perception.miss_rate",
            "0.08",
        ),
        (
            'visits = ["08:00-09:00"]\nperception = { false_rate = 0.1, miss_rate = 0.1 }',
            "person[0].perception.false_rate",
            "unknown",
        ),
    ],
)
def test_bad_days_and_dates_are_located(text: str, key: str, says: str) -> None:
    found = issues('[[person]]\nname = "Ana"\n' + text + "\n")
    assert key in found and says in found[key], found


def test_visits_on_different_days_may_share_hours_but_not_on_a_shared_day() -> None:
    ok = parse(
        '[[person]]\nname = "A"\nvisits = [{ at = "18:00-19:00", days = "mon" }, '
        '{ at = "18:00-19:00", days = "tue" }]\n'
    )
    assert len(ok.people[0].schedule.visits) == 2
    found = issues(
        '[[person]]\nname = "A"\nvisits = [{ at = "18:00-19:00", days = "mon-wed" }, '
        '{ at = "18:30-20:00", days = "wed,thu" }]\n'
    )
    assert "overlaps visits[0]" in found["person[0].visits[1]"]


def test_people_scripted_and_poisson() -> None:
    loaded = parse(
        '[[person]]\nname = "Ana"\nvisits = ["22:30-06:45", "08:15-09:00"]\njitter = "10m"\n'
        '[[person]]\nname = "visitor"\n'
        'arrivals = [{ between = "18:00-21:00", per_hour = 1 }, '
        '{ between = "09:00-12:00", per_hour = 0.5 }]\n'
        '[[person]]\nname = "friend"\narrivals = [{ between = "23:00-01:00", per_hour = 2 }]\n'
        'stay = { dist = "uniform", low = "5m", high = "10m" }\n'
    )
    ana, visitor, friend = loaded.people
    assert ana.name == "Ana"
    assert ana.schedule == Scripted(
        visits=(
            config.Visit(8 * HOUR + 15 * MINUTE, 9 * HOUR),  # sorted by start
            config.Visit(22 * HOUR + 30 * MINUTE, DAY + 6 * HOUR + 45 * MINUTE),
        ),
        jitter_ms=10 * MINUTE,
    )
    assert visitor.schedule == Poisson(
        arrivals=(
            config.RateWindow(9 * HOUR, 12 * HOUR, 0.5),
            config.RateWindow(18 * HOUR, 21 * HOUR, 1.0),
        )
    )
    assert visitor.schedule.stay == attrs.fields(Poisson).stay.default
    assert friend.schedule.arrivals == (config.RateWindow(23 * HOUR, DAY + HOUR, 2.0),)
    assert friend.schedule.stay == Uniform(5 * MINUTE, 10 * MINUTE)
    no_jitter = parse('[[person]]\nname = "B"\nvisits = ["08:00-09:00"]\n').people[0]
    assert no_jitter.schedule.jitter_ms == attrs.fields(Scripted).jitter_ms.default


def test_perception_partial() -> None:
    loaded = parse('[perception.music]\nfalse_rate = 0.1\nfalse_length = "4s"\n')
    base = Perception()
    assert loaded.perception == attrs.evolve(
        base, music=attrs.evolve(base.music, false_rate=0.1, false_ms=4 * SECOND)
    )


def test_perception_by_the_time_of_day() -> None:
    loaded = parse(
        "[perception.user]\nmiss_rate = 0.03\nby_time = [\n"
        '  { between = "20:00-07:00", miss_rate = 0.2 },\n'
        '  { between = "12:00-13:00", false_rate = 0.1, false_length = "5s" },\n]\n'
    )
    night, noon = loaded.perception.user.by_time
    assert (night.start_ms, night.end_ms, night.miss_rate) == (20 * HOUR, 31 * HOUR, 0.2)
    assert (night.miss_ms, night.false_rate) == (3 * SECOND, 0.0)  # the sensor's own values
    assert (noon.miss_rate, noon.false_rate, noon.false_ms) == (0.03, 0.1, 5 * SECOND)


@pytest.mark.parametrize(
    ("text", "key", "says"),
    [
        ("by_time = [{ miss_rate = 0.2 }]", "perception.user.by_time[0]", "missing between"),
        ('by_time = [{ between = "20:00-07:00" }]', "perception.user.by_time[0]", "at least one"),
        (
            'by_time = [{ between = "20:00-07:00", miss_rate = 0.2 }, '
            '{ between = "06:00-08:00", miss_rate = 0.1 }]',
            "perception.user.by_time[1].between",
            "overlaps by_time[0]",
        ),
        (
            'by_time = [{ between = "20:00-07:00", miss_rate = 2 }]',
            "perception.user.by_time[0].miss_rate",
            "[0, 1)",
        ),
        (
            'by_time = [{ between = "20:00-07:00", colour = 1 }]',
            "perception.user.by_time[0].colour",
            "unknown",
        ),
        ("by_time = []", "perception.user.by_time", "non-empty"),
    ],
)
def test_bad_perception_windows_are_located(text: str, key: str, says: str) -> None:
    found = issues("[perception.user]\n" + text + "\n")
    assert key in found and says in found[key], found
