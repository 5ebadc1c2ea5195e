"""Any TOML value in any scenario key (issue 28): the checker refuses it with a located message
(a ScenarioError, which the command line prints in one line with exit status 2), or the run it
describes finishes, trace and summary written. Nothing else: every other exception would be a
traceback on a user's terminal.

Hypothesis draws a key path of the lockdown house (top level, model, drives, stimuli,
behaviours, learners, exploration, perception, metrics, trace, people) and a value of any TOML
type, from the ordinary to the hostile (huge and subnormal numbers, NaN, durations of
1e-300 s, wrong types, nested tables), sets it as an override and runs the result briefly.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import attrs
import pytest
from conftest import LOCKDOWN
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from minisim import runner
from minisim.model.spaces import BEHAVIOURS, DRIVES, LEARNER_IDS
from minisim.scenario import ScenarioError, learning, load_scenario, model, people, records, top

#: The longest a drawn scenario is run for (its value is checked; its length is the test's).
RUN_MS = 20 * 60_000


def _paths() -> list[str]:
    out = [k for k in top.TOP_FIELDS]
    out += ["extends", "learning.mode", "learning.acting", "learning.learners"]
    out += [f"model.{k}" for k in model.MODEL_SCALARS]
    out += [f"model.drives.{d}.{k}" for d in DRIVES for k in model.DRIVE_FIELDS]
    out += [f"model.drives.{DRIVES[0]}.range"]
    out += [f"model.stimuli.{s}.{k}" for s in ("user", "music") for k in model.STIMULUS_FIELDS]
    out += [
        f"model.behaviours.{b}.{k}" for b in BEHAVIOURS for k in ("duration", "effects", "needs")
    ]
    out += [f"learners.{lid}.{k}" for lid in LEARNER_IDS for k in learning.LEARNER_FIELDS]
    out += [
        f"learners.q_learning.exploration.{k}"
        for spec in learning.EXPLORATION_FIELDS.values()
        for k in spec
    ]
    out += [f"perception.{s}.{k}" for s in ("user", "music") for k in records.SENSOR_FIELDS]
    out += [f"metrics.{k}" for k in records.METRICS_FIELDS]
    out += [f"trace.{k}" for k in records.TRACE_FIELDS]
    out += [f"person[0].{k}" for k in people.PERSON_KEYS if k != "calendar"]
    return sorted(set(out))


PATHS = _paths()

_numbers = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.sampled_from([0, 1, -1, 2**63, 10**400, 7]),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([1e-320, 5e-324, 1e-300, 1e308, -0.0, 0.5, 1e-9, 0.999999]),
)
_strings = st.one_of(
    st.text(max_size=12),
    st.sampled_from(
        [
            "1e-300s",
            "1ms",
            "0s",
            "3650d",
            "3651d",
            "1e308s",
            "08:00-09:00",
            "23:00-01:00",
            "mon-fri",
            "exponential",
            "paper",
            "2 Days",
            "nan",
            "inf s",
            "-5m",
        ]
    ),
)
_scalars = st.one_of(
    _numbers,
    _strings,
    st.booleans(),
    st.dates(min_value=dt.date(1, 1, 1)),
    st.datetimes(min_value=dt.datetime(1, 1, 1)),
)
_keys = st.sampled_from(
    ["at", "days", "between", "per_hour", "dist", "mean", "miss_rate", "min", "max", *DRIVES]
)
_hostile = st.sampled_from([1e-320, 5e-324, 1e-300, 1e308, 10**400, -(10**30), float("nan")])
#: Values of the right kind at the edges of sense, so that many drawn scenarios do run.
_plausible = st.one_of(
    st.floats(min_value=0, max_value=1),
    st.integers(min_value=0, max_value=100),
    st.sampled_from(["1ms", "0.2s", "5s", "1m", "2h", "1d", "0s", "1e-9s"]),
)
VALUES = st.one_of(
    _plausible,
    _plausible,
    _hostile,  # drawn as often as each other kind: they are what breaks a model
    _numbers,
    _scalars,
    st.lists(_scalars, max_size=3),
    st.dictionaries(_keys, _scalars, max_size=3),
    st.lists(st.dictionaries(_keys, _scalars, max_size=2), max_size=2),
)


@pytest.mark.slow
@settings(
    max_examples=400, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(path=st.sampled_from(PATHS), value=VALUES)
# the examples, and their neighbours: a rate whose reciprocal is a mean time
@example(path="perception.user.miss_rate", value=1e-320)
@example(path="perception.music.false_rate", value=5e-324)
@example(path="person[0].perception", value={"miss_rate": 1e-320})
@example(path="person[0].jitter", value="1e-300s")
@example(path="model.tick", value="1e-300s")
@example(path="duration", value=10**400)
@example(path="model.stimuli.user.gain", value=1e-320)
# found by this test: a person's name names a field of the trace's presence messages
@example(path="person[0].name", value="\x08")
@example(path="person[0].name", value='a"b')
def test_any_value_in_any_key_is_refused_with_its_place_or_runs(tmp_path_factory, path, value):
    overrides = {path: value}
    if path != "duration":
        overrides["duration"] = "20m"
    if path != "metrics.judge_households":
        overrides["metrics.judge_households"] = 0
    try:
        scenario = load_scenario(LOCKDOWN, overrides)
    except ScenarioError as exc:
        message = str(exc)
        assert str(LOCKDOWN) in message, message  # located: the file, then the key
        event("refused by the checker")
        return
    event("run")
    if scenario.duration_ms > RUN_MS:
        scenario = attrs.evolve(scenario, duration_ms=RUN_MS)
    out = Path(tmp_path_factory.mktemp("run"))
    done = runner.execute(runner.RunSpec(scenario, 1, trace=out / "run.mcap"))
    assert done.summary["sim_seconds"] == scenario.duration_ms / 1000
    assert (out / "run.mcap").stat().st_size > 0
