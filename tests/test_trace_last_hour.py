"""``/last_hour``, the lanes and the Q table at the start: what the viewer's tabs read.

Each window is checked against the lossless topics of the same trace (the same points, the
clock worked out again with ``datetime``), in shared and twins mode and for a run that starts
late in the evening (windows across midnight); the lanes against the chunk index a viewer
reads.
"""

from __future__ import annotations

import datetime as dt
from pathlib import Path

import attrs
import orjson
import pytest
from mcap.reader import make_reader

from minisim.model.spaces import DRIVES, MOTIVATIONS
from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.trace import last_hour
from minisim.trace import schemas as sc
from minisim.trace.core import start_ns
from minisim.trace.writer import TraceWriter

LOCKDOWN = Path(__file__).resolve().parent.parent / "scenarios" / "lockdown-house.toml"

FIELDS = {
    "drives": (*DRIVES, "wellbeing"),
    "motivations": MOTIVATIONS,
    "stimuli": ("user", "music"),
}


def _trace(tmp_path, mode, *, duration="3h", start=None):
    scenario = load_scenario(LOCKDOWN, {"duration": duration})
    if start is not None:
        scenario = attrs.evolve(scenario, start=start)
    path = tmp_path / f"{mode}.mcap"
    with TraceWriter(path, scenario, seed=2, mode=mode) as writer:
        result = simulation.run(scenario, 2, mode=mode, subscribers=[writer])
    with open(path, "rb") as f:
        messages = [
            (c.topic, m.log_time, orjson.loads(m.data))
            for _, c, m in make_reader(f).iter_messages(log_time_order=True)
        ]
    return scenario, result, messages


def _clock_h(scenario, window_start_ns, ns):
    """The wall-clock hour of ``ns`` counted from midnight of the day the window starts."""
    t0 = start_ns(scenario)
    start = scenario.start.replace(tzinfo=None)

    def wall(x):
        return start + dt.timedelta(microseconds=(x - t0) // 1000)

    midnight = dt.datetime.combine(wall(window_start_ns).date(), dt.time())
    return (wall(ns) - midnight).total_seconds() / 3600


def _check_windows(scenario, result, messages, prefix=""):
    windows = [(t, m) for topic, t, m in messages if topic == f"{prefix}{sc.LAST_HOUR_TOPIC}"]
    t0 = start_ns(scenario)
    every, span = last_hour.EVERY_MS * 10**6, last_hour.SPAN_MS * 10**6
    end = t0 + result.sim_ms * 10**6
    # One every ten minutes, and one at the end of the run.
    expected = list(range(t0 + every, end + 1, every))
    if expected[-1] != end:
        expected.append(end)
    assert [t for t, _ in windows] == expected
    lossless = {
        kind: [(t, m) for topic, t, m in messages if topic == f"{prefix}/{kind}"] for kind in FIELDS
    }
    for t, window in windows:
        start = max(t0, t - span)
        assert window["start"] == (
            scenario.start + dt.timedelta(microseconds=(start - t0) // 1000)
        ).strftime("%Y-%m-%d %H:%M:%S")
        for kind, fields in FIELDS.items():
            want = [(u, m) for u, m in lossless[kind] if start <= u <= t]
            got = window[kind]
            assert len(got) == len(want), (kind, window["end"])
            for point, (u, m) in zip(got, want, strict=True):
                assert point == {"clock_h": point["clock_h"], **{f: m[f] for f in fields}}
                assert point["clock_h"] == pytest.approx(_clock_h(scenario, start, u), abs=6e-6)
    return windows


def test_each_window_holds_the_lossless_points_of_its_hour_with_their_clock(tmp_path):
    scenario, result, messages = _trace(tmp_path, "shared")
    windows = _check_windows(scenario, result, messages)
    assert len(windows) == 18
    # The lockdown house starts at 08:00: the first full hour's clock runs from 8 to 9.
    first_hour = windows[5][1]["drives"]
    assert 8 <= first_hour[0]["clock_h"] < 8.01 and 8.99 < first_hour[-1]["clock_h"] <= 9


def test_a_window_across_midnight_keeps_counting_past_24(tmp_path):
    start = dt.datetime(2020, 9, 14, 23, 15)
    scenario, result, messages = _trace(tmp_path, "shared", duration="2h", start=start)
    windows = _check_windows(scenario, result, messages)
    crossing = [m for t, m in windows if m["start"].startswith("2020-09-14 23")]
    assert crossing and max(p["clock_h"] for p in crossing[-1]["drives"]) > 24
    after = [m for t, m in windows if m["start"].startswith("2020-09-15")]
    assert after and all(p["clock_h"] < 24 for p in after[0]["drives"])


def test_twins_have_a_window_per_robot(tmp_path):
    scenario, result, messages = _trace(tmp_path, "twins", duration="1h")
    for robot in ("q_learning", "q_lambda", "dyna_q_plus"):
        _check_windows(scenario, result, messages, prefix=f"/{robot}")


def test_lanes_keep_the_overview_in_chunks_of_its_own_and_a_q_table_opens_the_run(tmp_path):
    scenario, _, messages = _trace(tmp_path, "shared", duration="6h")
    with open(tmp_path / "shared.mcap", "rb") as f:
        summary = make_reader(f).get_summary()
    topic = {cid: ch.topic for cid, ch in summary.channels.items()}
    size = {lane: 0 for lane in (0, 1, 2, 3)}
    for index in summary.chunk_indexes:
        lanes = {sc.lane(topic[cid]) for cid in index.message_index_offsets}
        assert len(lanes) == 1, lanes
        size[lanes.pop()] += index.uncompressed_size
    # What the Overview tab reads (the hour lane) is a small part of the file.
    assert 0 < size[sc.HOUR_LANE] < 0.02 * sum(size.values())
    assert {sc.lane(topic[c]) for c in topic if topic[c].endswith("/hour")} == {sc.HOUR_LANE}
    t0 = start_ns(scenario)
    for learner in ("q_learning", "q_lambda", "dyna_q_plus"):
        first = next(
            (t, m) for name, t, m in messages if name == sc.learner_topic(learner, "qtable")
        )
        assert first[0] == t0 and len(first[1]["rows"]) == 16
