"""Traces written and read back with the mcap reader, for the trace tests (test_trace*.py,
test_gym.py): a traced run, every message in file order, each lane's messages in time order,
and the contract's topics."""

from __future__ import annotations

from pathlib import Path

import orjson
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader

from minisim.sim import simulation
from minisim.trace import schemas as sc
from minisim.trace.writer import TraceWriter

ROOT = Path(__file__).resolve().parent.parent
LOCKDOWN = ROOT / "scenarios" / "lockdown-house.toml"


#: The contract's topics of every run, learners aside.
HOUSEHOLD_TOPICS = frozenset(
    {
        "/drives",
        "/stimuli",
        "/motivations",
        "/household/presence",
        "/perception",
        "/music_player",
        "/behaviour",
        "/log",
        "/overview/minute",
        "/overview/hour",
        "/last_hour",
    }
)
#: The learners' topics of a shared-mode run.
LEARNER_TOPICS = frozenset({"/learners/step", "/learners/minute", "/learners/hour"})


def write_trace(path, scenario, seed=0, mode="shared"):
    with TraceWriter(path, scenario, seed=seed, mode=mode) as writer:
        result = simulation.run(scenario, seed, mode=mode, subscribers=[writer], keep_steps=True)
    return result, writer


def assert_each_lane_in_time_order(messages):
    """In file order, each lane's messages (so each topic's) never go back in time: the lanes'
    chunks overlap (``mcapfile``); a reader that merges them has every message in order."""
    for lane in (sc.DETAIL_LANE, sc.HOUR_LANE, sc.MINUTE_LANE, sc.WINDOW_LANE):
        mine = [t for topic, t, *_ in messages if sc.lane(topic) == lane]
        assert mine and all(a <= b for a, b in zip(mine, mine[1:], strict=False)), lane


def read_all(path):
    """(topic, log_time, message) in file order, and the summary."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        schemas = {cid: summary.schemas[ch.schema_id] for cid, ch in summary.channels.items()}
    out = []
    with open(path, "rb") as f:
        channels = {}
        for record in StreamReader(f, validate_crcs=True).records:
            kind = type(record).__name__
            if kind == "Channel":
                channels[record.id] = record.topic
            elif kind == "Message":
                out.append(
                    (
                        channels[record.channel_id],
                        record.log_time,
                        orjson.loads(record.data),
                        record.channel_id,
                    )
                )
    return out, summary, schemas
