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
