"""A person's routine from an iCalendar file (D-29): expanded by the real libraries over the
run, in the scenario's wall time, checked like every other key, and the same run as the TOML
routine it spells."""

from __future__ import annotations

import datetime as dt
import io
from pathlib import Path

import pytest
from conftest import run_minisim
from mcap.reader import make_reader

from minisim import runner
from minisim.household import calendar as ical
from minisim.model.config import Calendar
from minisim.runner.keys import scenario_digest
from minisim.scenario import ScenarioError, load_scenario
from minisim.sim import simulation

HEAD = "BEGIN:VCALENDAR\nVERSION:2.0\nPRODID:-//minisim tests//EN\n"
TAIL = "END:VCALENDAR\n"


def ics(*events: str) -> str:
    return HEAD + "".join(f"BEGIN:VEVENT\n{e.strip()}\nEND:VEVENT\n" for e in events) + TAIL


WEEKDAY_EVENINGS = """
UID:evening@test
SUMMARY:Evening
DTSTART:20200914T180000
DTEND:20200914T220000
RRULE:FREQ=WEEKLY;BYDAY=MO,TU,WE,TH,FR
"""


def house(tmp_path: Path, calendar: str | None, extra: str = "", **top: str) -> Path:
    """A one-person scenario in ``tmp_path`` whose person reads ``calendar`` (if given)."""
    lines = ['name = "cal"', "start = 2020-09-14T08:00:00", 'duration = "7d"']
    lines += [f'{k} = "{v}"' for k, v in top.items()]
    lines += ["", "[[person]]", 'name = "Ana"']
    if calendar is not None:
        (tmp_path / "ana.ics").write_text(calendar)
        lines.append('calendar = "ana.ics"')
    path = tmp_path / "house.toml"
    path.write_text("\n".join(lines) + "\n" + extra)
    return path


def spans(scenario, seed: int = 0) -> list[tuple[dt.datetime, dt.datetime]]:
    """Ana's presence as a run meets it (the Presence records), in wall time."""
    from minisim import events as ev

    records = []
    simulation.run(scenario, seed, subscribers=[records.append])
    start, out, since = scenario.start, [], None
    for r in records:
        if isinstance(r, ev.Presence):
            t = start + dt.timedelta(milliseconds=r.t_ms)
            if r.present:
                since = t
            else:
                out.append((since, t))
    return out


def test_a_weekly_rule_with_an_exdate_and_a_moved_occurrence(tmp_path):
    moved = """
UID:evening@test
SUMMARY:Evening (late)
RECURRENCE-ID:20200917T180000
DTSTART:20200917T200000
DTEND:20200917T230000
"""
    rule = WEEKDAY_EVENINGS + "EXDATE:20200916T180000\n"
    scenario = load_scenario(house(tmp_path, ics(rule, moved)))
    got = spans(scenario)
    day = lambda d, a, b: (dt.datetime(2020, 9, d, a), dt.datetime(2020, 9, d, b))  # noqa: E731
    # Mon, Tue; Wednesday excluded; Thursday moved to 20-23; Fri; the next Monday is the end
    assert got == [day(14, 18, 22), day(15, 18, 22), day(17, 20, 23), day(18, 18, 22)]


def test_an_all_day_event_is_a_day_away_and_calendar_and_visits_combine(tmp_path):
    trip = "UID:trip@test\nSUMMARY:Trip\nDTSTART;VALUE=DATE:20200915\nDTEND;VALUE=DATE:20200917\n"
    path = house(tmp_path, ics(WEEKDAY_EVENINGS, trip), 'visits = ["07:00-07:30"]\n')
    got = spans(load_scenario(path, {"duration": "4d"}))
    days = sorted({a.date() for a, _ in got})
    # away on the 15th and 16th (DTEND is excluded): nothing then, mornings and evenings else
    # (the run is Monday 08:00 to Friday 08:00)
    assert days == [dt.date(2020, 9, 14), dt.date(2020, 9, 17), dt.date(2020, 9, 18)]
    assert (dt.datetime(2020, 9, 17, 7), dt.datetime(2020, 9, 17, 7, 30)) in got
    assert (dt.datetime(2020, 9, 14, 18), dt.datetime(2020, 9, 14, 22)) in got


def test_a_zoned_calendar_across_a_dst_change_keeps_wall_time_and_24_hour_days(tmp_path):
    """Europe/Madrid leaves summer time on 2020-10-25. An event written in the zone stays at
    18:00 wall time; one written in UTC (16:00Z) moves from 18:00 to 17:00; consecutive
    evenings are 24 simulated hours apart on either side (the clock is wall time)."""
    zoned = (
        "UID:z@test\nSUMMARY:Zoned\nDTSTART;TZID=Europe/Madrid:20201022T180000\n"
        "DTEND;TZID=Europe/Madrid:20201022T190000\nRRULE:FREQ=DAILY;COUNT=6\n"
    )
    utc = "UID:u@test\nSUMMARY:UTC\nDTSTART:20201022T040000Z\nDTEND:20201022T050000Z\n"
    utc += "RRULE:FREQ=DAILY;COUNT=6\n"
    path = house(tmp_path, ics(zoned, utc), timezone="Europe/Madrid")
    text = path.read_text().replace("2020-09-14T08:00:00", "2020-10-22T00:00:00")
    path.write_text(text)
    scenario = load_scenario(path)
    expanded = ical.expand(
        scenario.people[0].calendar, scenario.start, scenario.start + dt.timedelta(days=7)
    )
    by = {}
    for e in expanded.events:
        by.setdefault(e.label, []).append(e.start)
    assert [t.hour for t in by['"Zoned"']] == [18] * 6
    # 04:00Z is 06:00 in summer time (to the 24th) and 05:00 after
    assert [t.hour for t in by['"UTC"']] == [6, 6, 6, 5, 5, 5]
    run_times = ical.run_spans(
        ical.Expanded(tuple(e for e in expanded.events if e.label == '"Zoned"'), ()), scenario.start
    )
    gaps = {b[0] - a[0] for a, b in zip(run_times, run_times[1:], strict=False)}
    assert gaps == {24 * 3_600_000}


def test_a_zoned_calendar_needs_the_scenarios_timezone(tmp_path):
    zoned = WEEKDAY_EVENINGS.replace("DTSTART:", "DTSTART;TZID=Europe/Madrid:").replace(
        "DTEND:", "DTEND;TZID=Europe/Madrid:"
    )
    path = house(tmp_path, ics(zoned))
    with pytest.raises(ScenarioError, match='add timezone = "Europe/Madrid"'):
        load_scenario(path)
    # floating times need none; a time zone that is not an IANA name is refused with a hint
    load_scenario(house(tmp_path, ics(WEEKDAY_EVENINGS)))
    with pytest.raises(ScenarioError, match='timezone: .*did you mean "Europe/Madrid"'):
        load_scenario(house(tmp_path, ics(WEEKDAY_EVENINGS), timezone="Europe/Madird"))


def test_an_ics_equal_to_a_toml_routine_gives_the_same_run(tmp_path):
    """The same household two ways: TOML visits on weekdays, and a calendar with the weekly
    rule they spell. Every message of the trace is the same, byte for byte, and so is the
    summary (the trace's metadata and attachments hold each scenario's own files)."""
    toml_dir, ics_dir = tmp_path / "toml", tmp_path / "ics"
    toml_dir.mkdir()
    ics_dir.mkdir()
    routine = 'visits = [{ at = "18:00-22:00", days = "mon-fri" }]\n'
    by_toml = load_scenario(house(toml_dir, None, routine))
    by_ics = load_scenario(house(ics_dir, ics(WEEKDAY_EVENINGS)))
    out = {}
    for name, scenario in (("toml", by_toml), ("ics", by_ics)):
        trace = tmp_path / name / "run.mcap"
        done = runner.execute(runner.RunSpec(scenario, 5, trace=trace))
        summary = {
            k: v
            for k, v in done.summary.items()
            if k not in ("wall_seconds", "scenario_path", "trace")
        }
        reader = make_reader(io.BytesIO(trace.read_bytes()))
        messages = [(c.topic, m.log_time, m.data) for _, c, m in reader.iter_messages()]
        attached = [a.name for a in make_reader(io.BytesIO(trace.read_bytes())).iter_attachments()]
        out[name] = (summary, messages, attached)
    assert out["toml"][0] == out["ics"][0]
    assert len(out["toml"][1]) > 1000 and out["toml"][1] == out["ics"][1]
    assert "ana.ics" in out["ics"][2] and "ana.ics" not in out["toml"][2]


def test_the_calendar_is_part_of_the_runs_identity_not_its_path(tmp_path):
    base = Calendar(text=ics(WEEKDAY_EVENINGS), path="a.ics")
    a = load_scenario(house(tmp_path, ics(WEEKDAY_EVENINGS)))
    later = ics(WEEKDAY_EVENINGS.replace("T220000", "T230000"))
    b = load_scenario(house(tmp_path, later))
    assert scenario_digest(a) != scenario_digest(b)
    moved = a.people[0].calendar.__class__(text=base.text, timezone=None, path="elsewhere.ics")
    import attrs

    c = attrs.evolve(a, people=(attrs.evolve(a.people[0], calendar=moved),))
    assert scenario_digest(c) == scenario_digest(a)
    # a scenario without a calendar keeps the digest it had before calendars existed
    plain = load_scenario(house(tmp_path, None, 'visits = ["18:00-22:00"]\n'))
    assert "calendar=" not in repr(plain) and "timezone=" not in repr(plain)


@pytest.mark.parametrize(
    ("calendar", "extra", "message"),
    [
        (
            None,
            "",
            r"expected visits \(a daily script\), arrivals \(Poisson arrivals\) or a calendar",
        ),
        ("BEGIN:VCALENDAR\nnot a line\nEND:VCALENDAR\n", "", "ana.ics: line 2: "),
        ("root:x:0:0:root:/root:/bin/bash\n", "", "ana.ics: expected an iCalendar file"),
        (
            ics("UID:x\nSUMMARY:No start\nDTEND:20200914T180000"),
            "",
            'line 6: "No start": expected a DTSTART',
        ),
        (  # the parser keeps a misspelled name as an extension property
            ics(WEEKDAY_EVENINGS.replace("DTSTART:", "DTSTRAT:")),
            "",
            'line 7: "Evening": expected a DTSTART, found DTSTRAT: did you mean DTSTART?',
        ),
        (
            ics(WEEKDAY_EVENINGS.replace("DTEND:", "DTEDN:")),
            "",
            'line 8: "Evening": expected a DTEND, found DTEDN: did you mean DTEND?',
        ),
        (
            ics(WEEKDAY_EVENINGS.replace("DTEND:20200914T220000", "DTEND:20200915T230000")),
            "",
            r'"Evening" Mon 2020-09-14 18:00-Tue 23:00: lasts more than a day',
        ),
        (
            ics(
                WEEKDAY_EVENINGS,
                "UID:y\nSUMMARY:Gym\nDTSTART:20200915T210000\nDTEND:20200915T230000",
            ),
            "",
            r'expected visits that do not overlap, found "Evening" Tue 2020-09-15 18:00-22:00 '
            r'overlaps "Gym" Tue 2020-09-15 21:00-23:00',
        ),
        (
            ics(WEEKDAY_EVENINGS),
            'visits = ["21:30-23:00"]\n',
            r'"Evening" Mon 2020-09-14 18:00-22:00 overlaps visits\[0\] Mon 2020-09-14 21:30-23:00',
        ),
        (
            ics(WEEKDAY_EVENINGS),
            'arrivals = [{ between = "08:00-09:00", per_hour = 1 }]\n',
            "not arrivals",
        ),
        (  # icalendar's own message quotes the whole file
            ics(WEEKDAY_EVENINGS).replace("END:VCALENDAR\n", ""),
            "",
            r"ana.ics: expected one calendar, BEGIN:VCALENDAR ... END:VCALENDAR, each BEGIN: "
            r"line closed by its END: line \(is one missing\?\)$",
        ),
        (  # the expander would swap them
            ics(WEEKDAY_EVENINGS.replace("DTEND:20200914T220000", "DTEND:20200914T100000")),
            "",
            r'line 8: "Evening": DTEND 20200914T100000 is before DTSTART 20200914T180000',
        ),
        (  # the parser would read it as floating
            ics(WEEKDAY_EVENINGS.replace("DTSTART:", "DTSTART;TZID=Europe/Madird:")),
            "",
            r'line 7: "Evening": DTSTART\'s time zone "Europe/Madird" is neither an IANA time '
            r'zone nor defined in the calendar \(a VTIMEZONE\).*did you mean "Europe/Madrid"',
        ),
        (  # refused before the expander walks it (a minute per million occurrences)
            ics(WEEKDAY_EVENINGS.replace("FREQ=WEEKLY;BYDAY=MO,TU,WE,TH,FR", "FREQ=SECONDLY")),
            "",
            r'"Evening": RRULE FREQ=SECONDLY;INTERVAL=1 repeats every 1 s, more than 200 times a '
            r"day",
        ),
        (  # refused after 200 a day of the span, not expanded to the end first
            ics(
                "UID:m\nSUMMARY:Many\nDTSTART:20200914T080000\nDURATION:PT1M\nRDATE:"
                + ",".join(
                    f"202009{14 + i // 288:02d}T{i % 288 // 12:02d}{i % 12 * 5:02d}00"
                    for i in range(2016)
                )
            ),
            "",
            r'"Many" and the rest: more than 1,800 occurrences from 2020-09-13 to 2020-09-22 '
            r"\(at most 200 a day\): a rule repeats too often",
        ),
    ],
)
def test_bad_calendars_are_named_by_person_and_key(tmp_path, calendar, extra, message):
    path = house(tmp_path, calendar, extra)
    with pytest.raises(ScenarioError, match=message) as info:
        load_scenario(path)
    assert str(path) in str(info.value) and 'person "Ana"' in str(info.value)


def test_a_missing_calendar_is_a_usage_error_naming_the_file(tmp_path):
    path = house(tmp_path, None, 'calendar = "missing.ics"\n')
    done = run_minisim("run", path, "--duration", "1h", "--no-trace", cwd=tmp_path)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    assert 'person "Ana": calendar: cannot read "missing.ics"' in done.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["house.toml"]  # nothing written


def test_a_rule_with_no_occurrence_in_the_run_is_named_in_a_warning(tmp_path):
    gone = "UID:old@test\nSUMMARY:Old class\nDTSTART:20190101T100000\nDTEND:20190101T110000\n"
    gone += "RRULE:FREQ=WEEKLY;COUNT=3\n"
    scenario = load_scenario(house(tmp_path, ics(WEEKDAY_EVENINGS, gone)))
    assert scenario.warnings == (
        'person "Ana": calendar ana.ics: "Old class" has no occurrence between 2020-09-14 08:00 '
        "and 2020-09-21 08:00",
    )


def test_odd_but_runnable_dates_are_warnings(tmp_path):
    nothing = ics(
        WEEKDAY_EVENINGS.replace("RRULE:FREQ=WEEKLY;BYDAY=MO,TU,WE,TH,FR", "").replace(
            "20200914", "20190914"
        )
    )
    path = house(tmp_path, nothing, 'away = ["2021-01-01"]\n')
    scenario = load_scenario(path)
    assert any(
        "calendar ana.ics has no event between 2020-09-14 08:00" in w for w in scenario.warnings
    )
    assert any("away 2021-01-01 is outside the run" in w for w in scenario.warnings)
    done = run_minisim("schedule", path, "--days", "1", cwd=tmp_path)
    assert done.returncode == 0 and 'warning: person "Ana": away 2021-01-01' in done.stderr


def test_an_occurrence_where_the_expanded_span_ends_is_left_out_as_between_does(tmp_path):
    """The span is the run's and a day either side (2020-09-13 08:00 to 2020-09-22 08:00): an
    instant starting exactly at its end is not one of the run's (it would be refused as a visit
    that does not end after its start)."""
    late = ics(WEEKDAY_EVENINGS, "UID:r\nSUMMARY:Reminder\nDTSTART:20200922T080000")
    (warning,) = load_scenario(house(tmp_path, late)).warnings
    assert '"Reminder" has no occurrence between 2020-09-14 08:00' in warning


def test_a_run_cut_short_warns_only_of_what_the_file_itself_has(tmp_path):
    """--duration 6h leaves the routine's later days away and events outside the run, as
    meant: no warning; what lies outside the file's own run still warns, and so does what
    another option sets."""

    def warnings(path, overrides):
        return load_scenario(path, overrides, own_values=True).warnings

    once = "UID:o\nSUMMARY:Once\nDTSTART:20190101T100000\nDTEND:20190101T110000"
    path = house(tmp_path, ics(WEEKDAY_EVENINGS, once), 'away = ["2020-09-18"]\n')
    (own,) = warnings(path, {})
    assert '"Once" has no occurrence' in own
    (short,) = warnings(path, {"duration": "6h"})  # not the evenings, not the day away
    assert '"Once" has no occurrence between 2020-09-14 08:00 and 2020-09-14 14:00' in short
    assert warnings(path, {"duration": "6h", "person[0].away": ["2030-01-01"]})[0].startswith(
        'person "Ana": away 2030-01-01 is outside the run'
    )
    moved = warnings(path, {"duration": "6h", "start": "2020-09-20T08:00:00"})
    assert any("away 2020-09-18 is outside the run" in w for w in moved)
    # without own_values (a sweep's or a study's cells) every warning is the run's
    assert len(load_scenario(path, {"duration": "6h"}).warnings) == 2
    odd = house(tmp_path, ics(WEEKDAY_EVENINGS), 'away = ["2021-01-01"]\n')
    for overrides in ({}, {"duration": "6h"}, {"duration": "30d"}):
        (warning,) = warnings(odd, overrides)
        assert warning.startswith('person "Ana": away 2021-01-01 is outside the run')
