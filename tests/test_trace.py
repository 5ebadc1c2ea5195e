"""One 8-hour trace read back with the mcap reader: every message against a schema Lichtblick
reads, the contract's topics, log times, metadata, learner steps, presence, the states closed at
the end, the recent log, and what ``minisim inspect`` shows of traces."""

from __future__ import annotations

import datetime as dt
import io
import json

import jsonschema
import numpy as np
import pytest
from conftest import run_minisim
from mcap.reader import make_reader
from rich.console import Console
from trace_helpers import (
    HOUSEHOLD_TOPICS,
    LEARNER_TOPICS,
    LOCKDOWN,
    assert_each_lane_in_time_order,
    read_all,
    write_trace,
)

from minisim.model.spaces import BEHAVIOURS, N_STATES, SHORT_NAMES, state_label
from minisim.scenario import load_scenario
from minisim.trace.core import start_ns
from minisim.trace.inspect import inspect_trace, render


@pytest.fixture(scope="module")
def day_trace(tmp_path_factory):
    path = tmp_path_factory.mktemp("trace") / "day.mcap"
    scenario = load_scenario(LOCKDOWN, {"duration": "8h"})
    result, writer = write_trace(path, scenario, seed=4)
    return path, scenario, result, writer


def _lichtblick_problems(schema, where="$"):
    """What makes Lichtblick drop a channel: $ref, null, union types, untyped properties."""
    problems = []
    if "$ref" in schema:
        problems.append(f"{where}: $ref")
    t = schema.get("type")
    if isinstance(t, list) or t == "null":
        problems.append(f"{where}: type {t!r}")
    for name, sub in schema.get("properties", {}).items():
        if "type" not in sub:
            problems.append(f"{where}.{name}: no type")
        problems += _lichtblick_problems(sub, f"{where}.{name}")
    if "items" in schema:
        problems += _lichtblick_problems(schema["items"], f"{where}[]")
    return problems


@pytest.mark.slow
def test_every_message_validates_against_its_lichtblick_safe_schema(day_trace):
    path, _, _, writer = day_trace
    messages, summary, schemas = read_all(path)
    assert len(messages) == writer.messages == summary.statistics.message_count
    validators = {}
    for cid, schema in schemas.items():
        assert schema.encoding == "jsonschema"
        doc = json.loads(schema.data)
        assert _lichtblick_problems(doc) == [], schema.name
        validators[cid] = jsonschema.Draft202012Validator(doc)
    assert {ch.message_encoding for ch in summary.channels.values()} == {"json"}
    for topic, _, message, cid in messages:
        errors = list(validators[cid].iter_errors(message))
        assert not errors, (topic, message, errors[0].message)
        props = json.loads(schemas[cid].data)["properties"]
        assert set(message) == set(props), topic  # every field, nothing extra


def test_topics_of_the_contract_are_all_there(day_trace):
    path, *_ = day_trace
    messages, summary, _ = read_all(path)
    topics = {t for t, *_ in messages}
    expected = set(HOUSEHOLD_TOPICS | LEARNER_TOPICS)
    for lid in ("q_learning", "q_lambda", "dyna_q_plus"):
        expected |= {f"/learner/{lid}/qtable"}
    assert expected <= topics
    names = {summary.schemas[ch.schema_id].name for ch in summary.channels.values()}
    assert "foxglove.Log" in names and "minisim.Drives" in names


def test_log_times_are_the_deployment_dates_and_never_decrease(day_trace):
    path, scenario, result, _ = day_trace
    messages, summary, _ = read_all(path)
    times = [t for _, t, *_ in messages]
    assert_each_lane_in_time_order(messages)
    with open(path, "rb") as f:
        merged = [m.log_time for _, _, m in make_reader(f).iter_messages(log_time_order=True)]
    assert merged == sorted(times)
    times = merged
    t0 = int(dt.datetime(2020, 9, 14, 8, 0, tzinfo=dt.UTC).timestamp()) * 10**9
    assert start_ns(scenario) == t0
    assert times[0] == t0 and times[-1] == t0 + result.sim_ms * 10**6


def test_metadata_and_the_scenario_attachment(day_trace):
    path, scenario, *_ = day_trace
    with open(path, "rb") as f:
        reader = make_reader(f)
        (meta,) = [m for m in reader.iter_metadata() if m.name == "minisim"]
        (attachment,) = list(reader.iter_attachments())
    assert meta.metadata["seed"] == "4" and meta.metadata["mode"] == "shared"
    assert meta.metadata["scenario_text"] == scenario.source_text
    assert meta.metadata["minisim_version"]
    assert attachment.name == "lockdown-house.toml"
    assert attachment.data.decode() == scenario.source_text


def test_learner_steps_and_behaviours_match_the_run(day_trace):
    path, _, result, _ = day_trace
    messages, *_ = read_all(path)
    traj = result.robots["robot"].trajectory
    behaviours = [(t, m) for topic, t, m, _ in messages if topic == "/behaviour"]
    ends = [m["ended"] for _, m in behaviours if m["ended"]["outcome"]]
    assert [m["behaviour"] for m in ends] == traj.action
    assert [m["outcome"] for m in ends] == traj.outcome
    assert [m["reward"] for m in ends] == traj.reward
    assert [round(m["duration_s"] * 1000) for m in ends] == traj.duration_ms
    # One message per start; the end of each behaviour rides on the next one's start.
    assert all(m["running"] for _, m in behaviours)
    assert not behaviours[0][1]["ended"]["outcome"]
    for (_, before), (_, after) in zip(behaviours, behaviours[1:], strict=False):
        assert after["ended"]["behaviour"] == before["behaviour"]
    steps = [m for t, _, m, _ in messages if t == "/learners/step"]
    assert [m["action"] for m in steps] == traj.action
    for lid in ("q_learning", "q_lambda", "dyna_q_plus"):
        assert [m[lid]["q_after"] for m in steps] == traj.q_after[lid]
    last_q = [m for t, _, m, _ in messages if t == "/learner/dyna_q_plus/qtable"][-1]
    q = result.robots["robot"].learners["dyna_q_plus"].q
    # The table is for reading: greedy and paper first, values to 3 decimals (the exact ones
    # are the steps' q_after, checked above); the greedy action is that of the exact values.
    assert all(list(row)[:3] == ["state", "greedy", "paper"] for row in last_q["rows"])
    assert [
        [row[b] for b in row if b not in ("state", "greedy", "paper")] for row in last_q["rows"]
    ] == np.round(q, 3).tolist()
    assert [row["greedy"] for row in last_q["rows"]] == [BEHAVIOURS[a] for a in q.argmax(axis=1)]


@pytest.mark.slow
def test_inspect_summarizes_a_trace(day_trace, tmp_path):
    path, *_ = day_trace
    p = run_minisim("inspect", path, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    assert "/learner/dyna_q_plus/qtable" in p.stdout and "Behaviours run" in p.stdout
    assert "2020-09-14 08:00:00" in p.stdout and "agreement with the paper" in p.stdout
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(b"not an mcap file at all")
    p = run_minisim("inspect", bad, cwd=tmp_path)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert run_minisim("inspect", tmp_path / "none.mcap", cwd=tmp_path).returncode == 2


def test_presence_says_who_is_with_the_robot(day_trace):
    path, scenario, *_ = day_trace
    messages, *_ = read_all(path)
    presence = [m for topic, _, m, _ in messages if topic == "/household/presence"]
    assert presence
    names = {p.name for p in scenario.people}
    with_robot: set[str] = set()
    for m in presence:
        assert set(m) == {"person", "present", "count", "someone_with_robot", "people_with_robot"}
        (with_robot.add if m["present"] else with_robot.discard)(m["person"])
        listed = set(m["people_with_robot"].split(", ")) - {""}
        assert listed == with_robot <= names and len(listed) == m["count"]
        assert m["someone_with_robot"] == (m["count"] > 0)


def _render(info, width: int) -> list[str]:
    """What ``minisim inspect`` prints for ``info`` into a pipe ``width`` columns wide."""
    out = io.StringIO()
    render(info, Console(file=out, width=width))
    return out.getvalue().splitlines()


STATE_LABELS = [state_label(s) for s in range(N_STATES)]


def _learner_cells(lines: list[str], learner: str) -> list[str]:
    """The cells of ``learner``'s column in the (first) policy table that has one."""
    header = next(i for i, line in enumerate(lines) if f" {learner} " in line and "┃" in line)
    col = [c.strip() for c in lines[header].split("┃")].index(learner)
    rows = [line for line in lines[header + 1 :] if line.startswith("│")][:N_STATES]
    return [[c.strip() for c in row.split("│")][col] for row in rows]


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["shared", "twins"])
def test_inspect_fits_80_columns_without_cutting_a_state(tmp_path, monkeypatch, mode):
    scenario = load_scenario(LOCKDOWN, {"duration": "2h"})
    path = tmp_path / f"{mode}.mcap"
    write_trace(path, scenario, seed=2, mode=mode)
    info = inspect_trace(path)
    # The CLI with COLUMNS=80, its output going to a pipe (captured), and rendered directly.
    monkeypatch.setenv("COLUMNS", "80")
    p = run_minisim("inspect", path, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    for lines in (p.stdout.splitlines(), _render(info, 80)):
        # Tables fit 80 columns; a line of prose (the path heading) is one line however long
        # (the CLI's consoles soft-wrap: a message stays whole for grep in a pipe).
        boxed = [line for line in lines if line[:1] in "│┃┏┗┡└├╭╰┌"]
        assert boxed and max(map(len, boxed)) <= 80
        assert not [line for line in lines if "…" in line]
        first = [line.split("│")[1].strip() for line in lines if line.startswith("│ ")]
        for label in STATE_LABELS:
            assert label in first  # every state, whole, in a row of its own
        assert "abbreviated: game = play_game," in "\n".join(lines)
        assert "search = search_information" in "\n".join(lines)
        # One table, a column per learner, each cell the paper's ✓ or the learner's choice.
        assert sum("final greedy policy" in line.lower() for line in lines) == 1
        for lid, rows in info["policies"].items():
            assert _learner_cells(lines, lid) == [
                "✓" if g == paper else SHORT_NAMES.get(g, g) for _, g, paper in rows
            ]


def test_inspect_gives_each_learner_a_table_when_they_do_not_fit_side_by_side(day_trace):
    info = inspect_trace(day_trace[0])
    rows = next(iter(info["policies"].values()))
    info["policies"] = {f"learner_number_{i}": rows for i in range(5)}
    lines = _render(info, 80)
    assert max(map(len, lines)) <= 80 and not [line for line in lines if "…" in line]
    for i in range(5):
        assert any(f"learner_number_{i}: final greedy policy" in line for line in lines)
        assert _learner_cells(lines, f"learner_number_{i}") == [
            "✓" if g == paper else SHORT_NAMES.get(g, g) for _, g, paper in rows
        ]


@pytest.mark.slow
def test_presence_perception_and_music_are_closed_at_the_end_of_the_run(day_trace):
    """A viewer draws a state until its next message: the run's end repeats the state of each
    person, sensor and the music player, so the last band reaches the end."""
    path, scenario, *_ = day_trace
    messages, *_ = read_all(path)
    end = max(t for _, t, _, _ in messages)

    def split(topic):
        found = [(t, m) for name, t, m, _ in messages if name == topic]
        before = [m for t, m in found if t < end]
        return before, [m for t, m in found if t == end]

    presence, closing = split("/household/presence")
    assert [m["person"] for m in closing] == [p.name for p in scenario.people]
    for m in closing:
        assert m["present"] == [b for b in presence if b["person"] == m["person"]][-1]["present"]
        household = ("count", "someone_with_robot", "people_with_robot")
        assert [m[k] for k in household] == [presence[-1][k] for k in household]
    perception, closing = split("/perception")
    last_of = {m["sensor"]: m for m in perception}
    assert sorted(last_of) == ["music", "user"]
    assert closing == [last_of["music"], last_of["user"]]
    music, closing = split("/music_player")
    assert closing == [music[-1]]


def test_log_recent_holds_the_latest_ten_lines_newest_first(day_trace):
    """/log/recent is the Log's history at any seek: each message the last 10 /log lines."""
    path, *_ = day_trace
    messages, *_ = read_all(path)
    levels = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
    logged, recents = [], 0
    for topic, _t, m, _ in messages:
        if topic == "/log":
            when = dt.datetime.fromtimestamp(m["timestamp"]["sec"], dt.UTC)
            ms = m["timestamp"]["nsec"] // 1_000_000
            logged.append(
                {
                    "time": f"{when:%Y-%m-%d %H:%M:%S}.{ms:03d}",
                    "level": levels[m["level"]],
                    "message": m["message"],
                }
            )
        elif topic == "/log/recent":
            recents += 1
            assert m["lines"] == logged[::-1][:10]
    assert recents == len(logged) > 10
