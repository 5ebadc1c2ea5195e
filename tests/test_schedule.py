"""``minisim schedule``: the household a scenario describes, before a run — the same presence
a run with the same seed meets, as a table and a picture."""

from __future__ import annotations

import datetime as dt

from conftest import LOCKDOWN, run_minisim

from minisim import events as ev
from minisim.report import schedule
from minisim.scenario import load_scenario, parse_scenario
from minisim.sim import simulation


def test_the_schedule_is_the_presence_a_run_with_the_same_seed_meets():
    scenario = load_scenario(LOCKDOWN, {"duration": "2d"})
    found = schedule.presence(scenario, 3, 2)
    records = []
    simulation.run(scenario, 3, subscribers=[records.append])
    start = scenario.start
    lived = {}
    for r in records:
        if isinstance(r, ev.Presence):
            lived.setdefault(r.person, []).append(
                (start + dt.timedelta(milliseconds=r.t_ms), r.present)
            )
    for name, spans in found.items():
        drawn = [(t, True) for t, _ in spans] + [(t, False) for _, t in spans]
        # a stay still going at the run's end has no departure record
        end = start + dt.timedelta(days=2)
        assert sorted(x for x in drawn if x[0] < end) == sorted(lived[name]), name


def test_rows_show_each_date_and_who_is_home():
    scenario = parse_scenario(
        'start = "2020-09-14T00:00"\n'
        '[[person]]\nname = "Eva"\nvisits = [{ at = "10:00-12:00", days = "weekends" }]\n'
        '[[person]]\nname = "Tom"\nvisits = ["23:00-01:00"]\naway = ["2020-09-16"]\n',
        "s.toml",
    )
    found = schedule.presence(scenario, 0, 7)
    rows = schedule.rows(scenario, found, 7)
    assert [r[0] for r in rows] == [
        "Mon 2020-09-14",
        "Tue 2020-09-15",
        "Wed 2020-09-16",
        "Thu 2020-09-17",
        "Fri 2020-09-18",
        "Sat 2020-09-19",
        "Sun 2020-09-20",
    ]
    assert [r[1] for r in rows] == ["–"] * 5 + ["10:00–12:00"] * 2
    # Sunday night's visit runs into the start; Tuesday's into Wednesday, cut by the away date
    assert rows[0][2] == rows[1][2] == "00:00–01:00, 23:00–24:00"
    assert rows[2][2] == "away"  # away on the 16th: the 15th's night ends at midnight
    assert schedule.hours_home(found)["Eva"] == 4.0


def test_the_command_prints_the_table_and_draws_the_picture(tmp_path):
    p = run_minisim("schedule", LOCKDOWN, "--days", "2", "--plot", "s.png", cwd=tmp_path)
    assert p.returncode == 0 and p.stderr == "", p.stderr  # two days of the run's five
    assert "Mon 2020-09-14" in p.stdout and "Wed 2020-09-16" in p.stdout and "Ana" in p.stdout
    assert (tmp_path / "s.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (tmp_path / "notes.png").write_text("mine")
    p = run_minisim("schedule", LOCKDOWN, "--plot", "notes.png", cwd=tmp_path)
    assert p.returncode == 2 and "not a plot written by minisim" in p.stderr
    assert (tmp_path / "notes.png").read_text() == "mine"
    p = run_minisim("schedule", LOCKDOWN, "--days", "0", cwd=tmp_path)
    assert p.returncode == 2 and "from 1 to 366" in p.stderr
    p = run_minisim("schedule", LOCKDOWN, "--days", "7", cwd=tmp_path)
    assert p.returncode == 0 and "note: a run of this scenario lives 5d; the days after" in p.stderr


def test_the_picture_shades_the_hours_the_detector_sees_worse():
    scenario = load_scenario(LOCKDOWN.parent / "older-adult-with-carer.toml")
    found = schedule.presence(scenario, 0, 7)
    fig = schedule.figure(scenario, found, 7, 0)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "detector misses 15% of presence" in labels
    assert {"Carmen", "carer", "family"} <= set(labels)


def test_a_partial_last_date_says_where_it_ends_and_a_day_away_says_away():
    scenario = parse_scenario(
        'start = "2020-09-14T06:00"\n'
        '[[person]]\nname = "Eva"\nvisits = ["18:00-19:00"]\nuntil = "2020-09-14"\n',
        "s.toml",
    )
    rows = schedule.rows(scenario, schedule.presence(scenario, 0, 1), 1)
    assert [r[0] for r in rows] == ["Mon 2020-09-14", "Tue 2020-09-15 (to 06:00)"]
    assert [r[1] for r in rows] == ["18:00–19:00", "away"]  # no longer of the household
    # a visit running past the schedule's end is cut there, and so are the hours home
    early = parse_scenario(
        'start = "2020-09-14T06:00"\n[[person]]\nname = "Eva"\nvisits = ["05:00-07:00"]\n',
        "s.toml",
    )
    found = schedule.presence(early, 0, 1)
    assert schedule.rows(early, found, 1)[1][1] == "05:00–06:00"
    assert schedule.hours_home(found)["Eva"] == 2.0  # 06:00-07:00 and 05:00-06:00
