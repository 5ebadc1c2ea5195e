"""D-30: ``start_day = "by_seed"`` starts each seed's household (seed mod 7) days after
``start``, so that many households of a study or an evaluation meet every weekday of a weekly
routine; ``"fixed"``, the default, leaves every run as it was."""

from __future__ import annotations

import datetime as dt
import io

import attrs
from mcap.reader import make_reader

from minisim import runner
from minisim.model.config import for_seed
from minisim.report import schedule
from minisim.runner.keys import scenario_digest
from minisim.scenario import parse_scenario

TEXT = """
start = "2020-09-14T08:00"   # a Monday
duration = "1d"
{extra}
[[person]]
name = "Eva"
visits = [{{ at = "10:00-12:00", days = "weekends" }}, {{ at = "18:00-19:00", days = "mon" }}]
"""


def scenario(extra: str = ""):
    return parse_scenario(TEXT.format(extra=extra), "w.toml")


def test_each_seed_starts_its_household_on_its_own_weekday():
    by_seed = scenario('start_day = "by_seed"')
    for seed in range(14):
        found = schedule.presence(by_seed, seed, 1)["Eva"]
        day = dt.date(2020, 9, 14) + dt.timedelta(days=seed % 7)
        expected = {
            0: [(dt.datetime(2020, 9, 14, 18), dt.datetime(2020, 9, 14, 19))],
            5: [(dt.datetime(2020, 9, 19, 10), dt.datetime(2020, 9, 19, 12))],
            6: [(dt.datetime(2020, 9, 20, 10), dt.datetime(2020, 9, 20, 12))],
        }.get(seed % 7, [])
        assert for_seed(by_seed, seed).start.date() == day
        assert found == expected, seed
    fixed = scenario()
    assert all(for_seed(fixed, s) is fixed for s in range(7))
    assert schedule.presence(fixed, 5, 1) == schedule.presence(fixed, 0, 1)


def test_the_trace_starts_where_the_seeds_household_does(tmp_path):
    by_seed = attrs.evolve(scenario('start_day = "by_seed"'), duration_ms=3_600_000)
    trace = tmp_path / "run.mcap"
    runner.execute(runner.RunSpec(by_seed, 3, trace=trace))
    reader = make_reader(io.BytesIO(trace.read_bytes()))
    (meta,) = [m for m in reader.iter_metadata() if m.name == "minisim"]
    assert meta.metadata["start"] == "2020-09-17T08:00:00"  # Thursday: seed 3


def test_a_fixed_start_keeps_the_identity_it_had_and_by_seed_has_its_own():
    fixed, explicit, by_seed = (
        scenario(),
        scenario('start_day = "fixed"'),
        scenario('start_day = "by_seed"'),
    )
    assert scenario_digest(fixed) == scenario_digest(explicit)
    assert scenario_digest(by_seed) != scenario_digest(fixed)
    assert "start_day" not in repr(fixed)


# ------------------------------------------------------------------ D-31: spread over the week
def test_spread_keeps_the_first_seed_and_gives_seven_households_seven_weekdays():
    import numpy as np

    from minisim.model.config import spread_over_week

    rng = np.random.default_rng(5)
    for _ in range(50):
        seeds = [int(x) for x in rng.integers(0, 2**63, size=int(rng.integers(1, 20)))]
        spread = spread_over_week(seeds)
        assert spread[0] == seeds[0] and len(spread) == len(seeds)
        assert all(0 <= s < 2**63 and abs(s - t) < 7 for s, t in zip(spread, seeds, strict=True))
        days = [s % 7 for s in spread]
        assert days == [(seeds[0] + i) % 7 for i in range(len(seeds))]
        assert len(set(days[:7])) == min(7, len(seeds))
    top = 2**63 - 1  # the highest seed, on day 0 (2**63 - 1 is a multiple of 7)
    assert top % 7 == 0
    # the second household must start a day after the first's day 0: top + 1 is past 63
    # bits, so it moves a week down, to the same weekday
    assert spread_over_week([0, top]) == (0, top + 1 - 7)


def test_a_studys_household_sets_meet_every_weekday_and_a_runs_judging_too():
    from minisim.runner.policy_value import heldout_seeds
    from minisim.studies.robustness.households import Households

    sets = Households.of(3, 7, 7, 7)
    for seeds in (sets.learning, sets.search, sets.evaluation):
        assert sorted(s % 7 for s in seeds) == list(range(7))
    assert sorted(s % 7 for s in heldout_seeds(0, 7, weekly=True)) == list(range(7))
    # a household starting at a fixed date keeps the households it was judged on
    plain = heldout_seeds(0, 7)
    assert plain[0] == heldout_seeds(0, 7, weekly=True)[0] and len(set(plain)) == 7


def test_weekly_routine_tells_a_household_whose_days_differ():
    from minisim.model.config import weekly_routine

    assert weekly_routine(scenario())
    every_day = parse_scenario('[[person]]\nname = "A"\nvisits = ["08:00-09:00"]\n', "p.toml")
    assert not weekly_routine(every_day)
    poisson = parse_scenario(
        '[[person]]\nname = "A"\n'
        'arrivals = [{ between = "09:00-10:00", per_hour = 1, days = "weekdays" }]\n',
        "p.toml",
    )
    assert weekly_routine(poisson)


STUDY = """
name = "weekly"
learners = ["q_learning"]
seeds = 2
households = 2
search_households = 2
duration = "1d"
[[world]]
name = "family"
scenario = "{scenario}"
{extra}
[grid]
"perception.user.miss_rate" = [0, 0.1]
"""


def _study(extra: str):
    from pathlib import Path

    from minisim.studies.robustness.file import parse_study

    path = Path("scenarios/family-of-four.toml").resolve()
    return parse_study(STUDY.format(scenario=path, extra=extra), "weekly.toml")


def test_a_study_warns_once_of_a_weekly_world_that_starts_on_one_weekday():
    fixed = _study("")
    weekly = [w for w in fixed.warnings if "D-31" in w]
    assert len(weekly) == 1  # two cells, one world: once
    assert weekly[0].startswith("world family:") and "Mondays only" in weekly[0]
    assert 'start_day = "by_seed"' in weekly[0]
    by_seed = _study('set = { start_day = "by_seed" }')
    assert not [w for w in by_seed.warnings if "D-31" in w]
    # the scenario's own warnings reach the study too, named by world
    assert any(w.startswith('world family: person "Lucia": away') for w in fixed.warnings)
    # and the report keeps them with the results
    from minisim.studies.robustness import report
    from minisim.studies.robustness.households import Households

    text = report.markdown(fixed, [], Households.of(0, 2, 2, 2), command="cmd", digest="d")
    assert f"- {weekly[0]}" in text


def test_the_report_says_which_weekdays_each_household_set_starts_on():
    from minisim.studies.robustness.households import Households
    from minisim.studies.robustness.report import _start_days

    sets = Households.of(0, 2, 3, 7)
    (line, blank) = _start_days(_study('set = { start_day = "by_seed" }'), "family", sets)
    evaluation = line.partition("the evaluation households on ")[2]
    assert evaluation == "Mon 1, Tue 1, Wed 1, Thu 1, Fri 1, Sat 1, Sun 1." and blank == ""
    assert _start_days(_study(""), "family", sets) == []  # a fixed start: nothing to say


def test_a_household_starting_by_seed_is_checked_over_every_seeds_run():
    """The family's holiday week (26-30 Oct) lies past a 2-day run from Monday 19 Oct, but the
    run of a seed starting on Sunday 25 Oct lives 26 and 27 Oct: no warning then."""
    from minisim.scenario import load_scenario

    fixed = load_scenario("scenarios/family-of-four.toml", {"duration": "2d"})
    assert any("is outside the run (2020-10-19 to 2020-10-21)" in w for w in fixed.warnings)
    by_seed = {"duration": "2d", "start_day": "by_seed"}
    assert load_scenario("scenarios/family-of-four.toml", by_seed).warnings == ()
    early = {"duration": "2d", "start_day": "by_seed", "start": "2020-10-05T08:00"}
    warned = load_scenario("scenarios/family-of-four.toml", early).warnings
    assert any("outside every seed's run (2020-10-05 to 2020-10-13)" in w for w in warned)
