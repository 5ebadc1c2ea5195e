"""The household's processes: scripted and Poisson people, perception noise (docs/model.md §10)."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
import simpy
from scipy import stats

from minisim import rng as seeding
from minisim.household.people import intervals
from minisim.model.config import (
    DAY,
    HOUR,
    MINUTE,
    Exponential,
    Fixed,
    Person,
    Poisson,
    RateWindow,
    Scripted,
    Visit,
)
from minisim.sim.people import person_process
from minisim.sim.perception import NEVER, RandomBursts, ScriptedBursts, Sensor


def stream(seed=0):
    return seeding.stream(np.random.SeedSequence(seed))


MONDAY = dt.datetime(2020, 9, 14)


def at(tod_ms: int, day: dt.datetime = MONDAY) -> dt.datetime:
    """A run start at ``tod_ms`` after midnight of ``day`` (a Monday by default)."""
    return day + dt.timedelta(milliseconds=tod_ms)


def test_scripted_visits_repeat_daily_within_the_jitter():
    script = Scripted((Visit(9 * HOUR, 10 * HOUR), Visit(20 * HOUR, 21 * HOUR)), 10 * MINUTE)
    start_tod = 8 * HOUR
    spans = list(intervals(Person("a", script), stream(), at(start_tod), 3 * DAY))
    assert len(spans) == 6
    for i, (a, b) in enumerate(spans):
        day, visit = divmod(i, 2)
        nominal = script.visits[visit]
        base = day * DAY - start_tod
        assert abs(a - (base + nominal.start_ms)) <= 10 * MINUTE
        assert abs(b - (base + nominal.end_ms)) <= 10 * MINUTE
    assert all(b1 <= a2 for (_, b1), (a2, _) in zip(spans, spans[1:], strict=False))


def test_a_visit_crossing_midnight_is_one_stay_and_is_honoured_at_the_start():
    night = Scripted((Visit(22 * HOUR + 30 * MINUTE, 30 * HOUR + 45 * MINUTE),))
    # The run starts at 02:00, in the middle of the previous night's stay.
    spans = list(intervals(Person("n", night), stream(), at(2 * HOUR), 2 * DAY))
    assert spans[0] == (0, 4 * HOUR + 45 * MINUTE)
    assert spans[1] == (20 * HOUR + 30 * MINUTE, DAY + 4 * HOUR + 45 * MINUTE)
    assert spans[1][1] - spans[1][0] == 8 * HOUR + 15 * MINUTE


def test_jitter_that_would_overlap_visits_is_clamped():
    # Two visits 1 minute apart with 20 minutes of jitter: never overlapping, never empty.
    script = Scripted(
        (Visit(9 * HOUR, 9 * HOUR + 30 * MINUTE), Visit(9 * HOUR + 31 * MINUTE, 10 * HOUR)),
        20 * MINUTE,
    )
    spans = list(intervals(Person("a", script), stream(3), at(0), 30 * DAY))
    assert all(b > a for a, b in spans)
    assert all(b1 <= a2 for (_, b1), (a2, _) in zip(spans, spans[1:], strict=False))


def test_poisson_arrivals_follow_the_time_of_day_profile():
    # 2 arrivals/h between 10:00 and 12:00, 0 elsewhere; stays of 1 minute so the person is
    # almost always away and arrivals are close to the profile's Poisson process.
    schedule = Poisson((RateWindow(10 * HOUR, 12 * HOUR, 2.0),), Fixed(MINUTE))
    days = 400
    spans = list(intervals(Person("p", schedule), stream(), at(0), days * DAY))
    tods = [a % DAY for a, _ in spans]
    assert all(10 * HOUR <= t < 12 * HOUR for t in tods)
    # Expected count: 4 per day less the time spent present (≈ 1/30 of the window).
    expected = days * 4 * (1 - 4 * MINUTE / (2 * HOUR))
    assert abs(len(spans) - expected) < 4 * np.sqrt(expected)
    # Uniform within the window (a homogeneous rate there).
    p = stats.kstest([(t - 10 * HOUR) / (2 * HOUR) for t in tods], "uniform").pvalue
    assert p > 0.001


def test_poisson_windows_may_cross_midnight_and_stays_follow_their_distribution():
    schedule = Poisson((RateWindow(23 * HOUR, 25 * HOUR, 1.0),), Exponential(mean_ms=10 * MINUTE))
    spans = list(intervals(Person("p", schedule), stream(1), at(0), 300 * DAY))
    tods = [a % DAY for a, _ in spans]
    assert all(t >= 23 * HOUR or t < HOUR for t in tods)
    assert any(t < HOUR for t in tods) and any(t >= 23 * HOUR for t in tods)
    stays = np.array([b - a for a, b in spans])
    assert stays.mean() == pytest.approx(10 * MINUTE, rel=0.1)


def test_a_person_process_arrives_and_leaves_on_time():
    env = simpy.Environment()
    log = []
    spans = iter([(0, 1000), (5000, 7000)])
    env.process(person_process(env, spans, lambda present: log.append((env.now, present))))
    env.run()
    assert log == [(0, True), (1000, False), (5000, True), (7000, False)]


@pytest.mark.parametrize("fraction", [0.05, 0.3])
def test_noise_bursts_cover_their_fraction_of_the_time(fraction):
    bursts = RandomBursts(fraction, 3000, stream(2))
    horizon = 200 * HOUR
    t, covered, lengths = 0, 0, []
    while t < horizon:
        nxt = bursts.next_change(t)
        if bursts.active(t):
            covered += min(nxt, horizon) - t
            lengths.append(nxt - t)
        t = nxt
    assert covered / horizon == pytest.approx(fraction, rel=0.1)
    assert np.mean(lengths) == pytest.approx(3000, rel=0.1)


def test_no_noise_means_no_bursts():
    bursts = RandomBursts(0.0, 3000, stream(2))
    assert not bursts.active(10**9) and bursts.next_change(0) == NEVER


def _sensor_log(miss, false, truth_changes, until=20_000):
    env = simpy.Environment()
    log = []
    sensor = Sensor(env, "user", lambda p: log.append((env.now, p)))
    sensor.set_noise(ScriptedBursts(miss), ScriptedBursts(false))

    def truth():
        for t, value in truth_changes:
            yield env.timeout(t - env.now)
            sensor.set_truth(value)

    env.process(truth())
    env.run(until=until)
    return log


def test_a_miss_only_matters_while_present_and_a_false_detection_while_absent():
    # Present 5-10 s. Misses at 1-2 s (nobody there: no effect) and 6-7 s (a dropout);
    # false detections at 3-4 s (a ghost) and 8-12 s (overlapping presence, then a ghost
    # that lasts past the person's departure at 10 s).
    log = _sensor_log(
        miss=[(1000, 2000), (6000, 7000)],
        false=[(3000, 4000), (8000, 12000)],
        truth_changes=[(5000, True), (10_000, False)],
    )
    assert log == [
        (3000, True),
        (4000, False),  # ghost
        (5000, True),
        (6000, False),
        (7000, True),  # arrives, missed, seen again
        (12_000, False),  # leaves at 10 s unnoticed: the false detection holds until 12 s
    ]


def test_arriving_during_a_miss_is_noticed_when_it_ends():
    log = _sensor_log(miss=[(0, 3000)], false=[], truth_changes=[(1000, True)])
    assert log == [(3000, True)]


# --------------------------------------------------------------------------------------------
# Days and dates (D-26)

WEEK = frozenset(range(5))


def _days_of(spans, start=MONDAY):
    """The (weekday, date) of each interval's start."""
    out = []
    for a, _ in spans:
        t = start + dt.timedelta(milliseconds=a)
        out.append((t.weekday(), t.date()))
    return out


def test_a_visit_on_weekdays_happens_on_weekdays_only():
    script = Scripted((Visit(18 * HOUR, 19 * HOUR, WEEK),))
    spans = list(intervals(Person("a", script), stream(), at(0), 14 * DAY))
    assert len(spans) == 10
    assert {wd for wd, _ in _days_of(spans)} == set(range(5))


def test_a_visit_crossing_midnight_belongs_to_the_day_it_starts():
    script = Scripted((Visit(23 * HOUR, 25 * HOUR, frozenset({4})),))  # Friday 23:00-01:00
    spans = list(intervals(Person("a", script), stream(), at(0), 14 * DAY))
    assert [wd for wd, _ in _days_of(spans)] == [4, 4]
    assert all(b - a == 2 * HOUR for a, b in spans)


def test_changing_a_visits_days_leaves_the_other_visits_draws_alone():
    def spans(days):
        visits = (Visit(8 * HOUR, 9 * HOUR), Visit(12 * HOUR, 13 * HOUR, days))
        script = Scripted(visits, jitter_ms=20 * MINUTE)
        return list(intervals(Person("a", script), stream(4), at(0), 14 * DAY))

    def mornings(s):
        return [(a, b) for a, b in s if (a % DAY) < 10 * HOUR]

    every, weekends = spans(frozenset(range(7))), spans(frozenset({5, 6}))
    assert mornings(every) == mornings(weekends) and len(mornings(every)) == 14
    assert len(every) - len(weekends) == 10


def test_poisson_arrivals_on_weekends_only():
    schedule = Poisson((RateWindow(10 * HOUR, 20 * HOUR, 2.0, frozenset({5, 6})),), Fixed(MINUTE))
    spans = list(intervals(Person("p", schedule), stream(2), at(0), 28 * DAY))
    assert len(spans) > 50
    assert {wd for wd, _ in _days_of(spans)} <= {5, 6}


def test_away_dates_and_from_until_cut_the_presence_at_midnight():
    script = Scripted((Visit(22 * HOUR, 26 * HOUR),))  # every night 22:00-02:00
    person = Person(
        "a",
        script,
        away=((dt.date(2020, 9, 17), dt.date(2020, 9, 17)),),
        from_date=dt.date(2020, 9, 15),
        until_date=dt.date(2020, 9, 19),
    )
    spans = list(intervals(person, stream(), at(8 * HOUR), 10 * DAY))
    start = at(8 * HOUR)
    wall = [
        (start + dt.timedelta(milliseconds=a), start + dt.timedelta(milliseconds=b))
        for a, b in spans
    ]
    # from the 15th's midnight (the 14th's night is cut there); none at all on the 17th: the
    # 16th's night ends at its midnight and the 17th's does not start; the 19th's night is cut
    # at the end of the 19th
    assert wall[0] == (dt.datetime(2020, 9, 15), dt.datetime(2020, 9, 15, 2))
    assert all(
        not (
            dt.date(2020, 9, 17) == a.date()
            or dt.date(2020, 9, 17) == (b - dt.timedelta(milliseconds=1)).date()
        )
        for a, b in wall
    )
    assert (dt.datetime(2020, 9, 16, 22), dt.datetime(2020, 9, 17)) in wall
    assert wall[-1] == (dt.datetime(2020, 9, 19, 22), dt.datetime(2020, 9, 20))
    assert all(dt.date(2020, 9, 15) <= a.date() <= dt.date(2020, 9, 19) for a, _ in wall)


def _covered(bursts, t0, t1, step=1000):
    """The fraction of [t0, t1) a burst sequence covers, walking its bursts."""
    covered, t = 0, t0
    while t < t1:
        bursts.active(t)
        if bursts.start == NEVER:
            break
        a, b = max(bursts.start, t), min(bursts.end, t1)
        if a < t1:
            covered += max(0, b - a)
        t = max(bursts.end, t + 1)
    return covered / (t1 - t0)


def test_bursts_by_the_time_of_day_cover_each_windows_fraction():
    """D-27: inside 20:00-07:00 the miss bursts cover 40 % of the time, outside 3 %: measured
    over 60 days, each within 3 standard errors (the spread of the daily fractions)."""
    from minisim.sim.perception import WindowedBursts

    windows = [(20 * HOUR, 31 * HOUR, 0.4, 3000)]
    bursts = WindowedBursts(0.03, 3000, windows, 0, stream(9))
    inside, outside = [], []
    for day in range(60):
        base = day * DAY
        outside.append(_covered(bursts, base + 7 * HOUR, base + 20 * HOUR))
        inside.append(_covered(bursts, base + 20 * HOUR, base + 31 * HOUR))
    for xs, target in ((inside, 0.4), (outside, 0.03)):
        mean = float(np.mean(xs))
        se = float(np.std(xs, ddof=1) / np.sqrt(len(xs)))
        assert abs(mean - target) < 3 * se + 1e-3, (mean, target, se)


def test_a_window_with_no_bursts_has_none_and_the_sequence_goes_on_after_it():
    from minisim.sim.perception import WindowedBursts

    bursts = WindowedBursts(0.2, 2000, [(0, 12 * HOUR, 0.0, 2000)], 0, stream(3))
    starts = []
    while bursts.start < 10 * DAY:
        starts.append(bursts.start)
        bursts.active(bursts.end)
    assert starts and all(s % DAY >= 12 * HOUR for s in starts)


def test_windows_where_no_fraction_is_positive_mean_no_bursts_ever():
    """A sensor with no burst outside its windows and none inside them (the false detections
    of a by_time window that only changes miss_rate, under false_rate = 0): no burst, found
    at once. It used to search window boundary after boundary forever (a study cell hung)."""
    from minisim.sim.perception import WindowedBursts

    bursts = WindowedBursts(0.0, 2000, [(19 * HOUR, 23 * HOUR, 0.0, 5000)], 7 * HOUR, stream(1))
    assert bursts.start == bursts.end == NEVER
    assert not bursts.active(30 * DAY) and bursts.next_change(30 * DAY) == NEVER
