"""The MCAP trace read back with the mcap reader: schemas, order, lossless drives, determinism,
crash safety (docs/model.md D-1 for the drives' piecewise-linear paths)."""

from __future__ import annotations

import datetime as dt
import io
import json
import signal
import time
from pathlib import Path

import jsonschema
import numpy as np
import orjson
import pytest
from conftest import household_scenario, run_minisim, start_long_run, with_model
from mcap.reader import make_reader
from mcap.stream_reader import StreamReader
from rich.console import Console

from minisim.model.config import DAY, HOUR
from minisim.model.drives import FIXED
from minisim.model.spaces import BEHAVIOURS, N_STATES, SHORT_NAMES, state_label
from minisim.runner.summary import summarize
from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.trace import schemas as sc
from minisim.trace.core import start_ns
from minisim.trace.inspect import inspect_trace, render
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


def _max_error(points, truth):
    """Largest |linear interpolation of sorted (time, value) points - truth| over (time, value)
    pairs sorted by time (one merge pass)."""
    worst, i = 0.0, 0
    for t, expected in truth:
        while i + 1 < len(points) and points[i + 1][0] <= t:
            i += 1
        (t0, v0) = points[i]
        if i + 1 < len(points) and points[i + 1][0] > t0:
            t1, v1 = points[i + 1]
            value = v0 + (v1 - v0) * (t - t0) / (t1 - t0)
        else:
            value = v0
        worst = max(worst, abs(value - expected))
    return worst


@pytest.mark.slow
def test_drives_are_lossless_against_the_tick_integrator_over_a_day(tmp_path):
    # Interior ideals (social ideal 60) make deficits turn between bounds: those kinks too.
    scenario = with_model(household_scenario(duration_ms=DAY), integrator="tick")
    drives = list(scenario.model.drives)
    import attrs

    drives[2] = attrs.evolve(drives[2], ideal=60.0)
    scenario = with_model(scenario, drives=tuple(drives))
    path = tmp_path / "lossless.mcap"
    writer = TraceWriter(path, scenario, seed=2, mode="shared")
    sim = simulation.Simulation(scenario, 2, subscribers=[writer])
    world = sim.worlds["robot"]
    truth = []

    def probe():
        # NORMAL priority: runs after the tick process (URGENT) at each tick instant.
        env = world.env
        while True:
            truth.append((env.now, tuple(world.robot.clock.values)))
            yield env.timeout(scenario.model.tick_ms)

    world.env.process(probe())
    sim.run()
    writer.close()
    messages, *_ = read_all(path)
    t0 = start_ns(scenario)
    drive_pts = [((t - t0) // 10**6, m) for topic, t, m, _ in messages if topic == "/drives"]
    stim_pts = [((t - t0) // 10**6, m) for topic, t, m, _ in messages if topic == "/stimuli"]
    assert len(drive_pts) < len(truth) / 20  # a small fraction of the ticks
    errors = {}
    for i, name in enumerate(("tiredness", "boredom", "social", "knowledge")):
        ideal = scenario.model.drives[i].ideal
        errors[name] = _max_error(
            [(t, m[name]) for t, m in drive_pts], [(t, v[i] / FIXED) for t, v in truth]
        )
        errors[f"deficit_{name}"] = _max_error(
            [(t, m[f"deficit_{name}"]) for t, m in drive_pts],
            [(t, abs(v[i] / FIXED - ideal)) for t, v in truth],
        )
    for i, name in ((4, "user"), (5, "music")):
        errors[name] = _max_error(
            [(t, m[name]) for t, m in stim_pts], [(t, v[i] / FIXED) for t, v in truth]
        )
    assert max(errors.values()) < 1e-9, errors


@pytest.mark.slow
def test_same_seed_same_bytes_and_tracing_changes_nothing(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "6h"})
    a, _ = write_trace(tmp_path / "a.mcap", scenario, seed=7)
    b, _ = write_trace(tmp_path / "b.mcap", scenario, seed=7)
    c, _ = write_trace(tmp_path / "c.mcap", scenario, seed=8)
    # The same file named another way on the command line: the same bytes.
    elsewhere = load_scenario(
        ROOT / "scenarios" / ".." / "scenarios" / LOCKDOWN.name, {"duration": "6h"}
    )
    write_trace(tmp_path / "d.mcap", elsewhere, seed=7)
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "b.mcap").read_bytes()
    assert (tmp_path / "a.mcap").read_bytes() == (tmp_path / "d.mcap").read_bytes()
    assert (tmp_path / "a.mcap").read_bytes() != (tmp_path / "c.mcap").read_bytes()
    untraced = simulation.run(scenario, 7)
    strip = lambda s: {k: v for k, v in s.items() if k != "wall_seconds"}  # noqa: E731
    assert strip(summarize(untraced)) == strip(summarize(a))


@pytest.mark.slow
@pytest.mark.parametrize("mode", ["shared", "twins"])
def test_the_bytes_do_not_depend_on_how_the_run_is_sliced(tmp_path, monkeypatch, mode):
    # The writer takes its records at slice ends (a list's append in between): however the
    # run is cut, every record reaches it, in order.
    scenario = load_scenario(LOCKDOWN, {"duration": "5h"})
    write_trace(tmp_path / "hourly.mcap", scenario, seed=2, mode=mode)
    monkeypatch.setattr(simulation, "SLICE_MS", 13 * 60_000 + 7)
    write_trace(tmp_path / "sliced.mcap", scenario, seed=2, mode=mode)
    hourly = (tmp_path / "hourly.mcap").read_bytes()
    assert len(hourly) > 100_000
    if mode == "shared":
        assert hourly == (tmp_path / "sliced.mcap").read_bytes()
    else:
        # Twins' records interleave slice by slice: messages of the two robots at one instant
        # may swap places in the file, each topic's are the same.
        def by_topic(path):
            topics = {}
            for topic, t, message, _ in read_all(path)[0]:
                topics.setdefault(topic, []).append((t, message))
            return topics

        assert by_topic(tmp_path / "hourly.mcap") == by_topic(tmp_path / "sliced.mcap")


@pytest.mark.slow
def test_twins_trace_prefixes_robot_topics_and_logs_people_once(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "4h"})
    path = tmp_path / "twins.mcap"
    result, _ = write_trace(path, scenario, seed=1, mode="twins")
    messages, *_ = read_all(path)
    topics = {t for t, *_ in messages}
    for lid in result.robots:
        assert {f"/{lid}/drives", f"/{lid}/behaviour", f"/{lid}/learners/step"} <= topics
        assert {f"/{lid}/overview/minute", f"/{lid}/learners/hour"} <= topics
    assert "/drives" not in topics
    presence = [(t, m) for topic, t, m, _ in messages if topic == "/household/presence"]
    # The twins share one household: its people are logged once, as in a shared-mode run.
    write_trace(tmp_path / "shared.mcap", scenario, seed=1)
    shared, *_ = read_all(tmp_path / "shared.mcap")
    assert presence and presence == [
        (t, m) for topic, t, m, _ in shared if topic == "/household/presence"
    ]
    assert_each_lane_in_time_order(messages)


def _processes_mentioning(text: str) -> list[int]:
    """Live processes whose command line contains ``text`` (Linux /proc)."""
    found = []
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().decode(errors="replace")
                state = (entry / "stat").read_text().split(") ")[1][0]
            except OSError:
                continue
            if text in cmdline and state != "Z":
                found.append(int(entry.name))
    return found


@pytest.mark.slow
def test_a_killed_run_leaves_a_part_file_that_recover_turns_into_a_valid_trace(tmp_path):
    out = tmp_path / "killed.mcap"
    part = Path(f"{out}.part")
    proc = start_long_run(out, tmp_path)
    deadline = time.time() + 60
    while time.time() < deadline and (not part.exists() or part.stat().st_size < 200_000):
        time.sleep(0.2)
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    # The writer process sees its parent die (the pipe's EOF) and ends too, closing the file.
    deadline = time.time() + 20
    while time.time() < deadline and _processes_mentioning(str(out)):
        time.sleep(0.1)
    assert not _processes_mentioning(str(out))
    assert part.exists() and not out.exists()
    p = run_minisim("recover", part, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    saved = int(p.stdout.split("recovered ")[1].split()[0])
    assert saved > 1000
    messages, summary, _ = read_all(out)
    assert summary.statistics.message_count == saved == len(messages)
    assert_each_lane_in_time_order(messages)
    # Never overwrites what exists.
    again = run_minisim("recover", part, cwd=tmp_path)
    assert again.returncode == 2 and "already exists" in again.stderr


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


def test_drives_hz_adds_regular_samples(tmp_path):
    scenario = load_scenario(LOCKDOWN, {"duration": "1h", "trace.drives_hz": 1})
    _, writer = write_trace(tmp_path / "hz.mcap", scenario)
    messages, *_ = read_all(tmp_path / "hz.mcap")
    t0 = start_ns(scenario)
    seconds = {
        (t - t0) // 10**9
        for topic, t, *_ in messages
        if topic == "/drives" and (t - t0) % 10**9 == 0
    }
    assert set(range(0, 3600)) <= seconds
    assert HOUR  # one simulated hour at 1 Hz


def _trace_in_this_process(path: str) -> bool:
    import multiprocessing as mp

    scenario = load_scenario(LOCKDOWN, {"duration": "3h"})
    write_trace(Path(path), scenario, seed=4)
    return mp.current_process().daemon


def test_a_daemon_process_writes_the_same_trace_in_process(tmp_path):
    """Pool workers are daemons and may not start the writer's process: same bytes anyway."""
    import multiprocessing as mp

    here, there = tmp_path / "main.mcap", tmp_path / "daemon.mcap"
    assert not _trace_in_this_process(str(here))
    with mp.get_context("fork").Pool(1) as pool:
        assert pool.apply(_trace_in_this_process, (str(there),))  # it did run as a daemon
    assert there.read_bytes() == here.read_bytes()
    assert not there.with_name(there.name + ".part").exists()


def test_a_trace_carries_every_file_its_scenario_extends(tmp_path):
    """noisy-perception.toml extends lockdown-house.toml: the trace attaches both texts, so the
    trace alone is enough to run the scenario again."""
    root = Path(__file__).resolve().parent.parent / "scenarios"
    scenario = load_scenario(root / "noisy-perception.toml", {"duration": "30m"})
    path = tmp_path / "np.mcap"
    write_trace(path, scenario, seed=0)
    with path.open("rb") as f:
        attached = {a.name: a.data.decode() for a in make_reader(f).iter_attachments()}
    assert attached == {
        "noisy-perception.toml": (root / "noisy-perception.toml").read_text(),
        "lockdown-house.toml": (root / "lockdown-house.toml").read_text(),
    }


@pytest.mark.slow
def test_a_writer_never_closed_does_not_keep_the_program_from_ending(tmp_path):
    """The writing process ignores SIGTERM: without close() the program must still exit (the
    pipe closes at exit, the process ends), leaving a .part that recover reads."""
    out = tmp_path / "forgot.mcap"
    script = (
        "from pathlib import Path\n"
        "from minisim.sim import simulation\n"
        "from minisim.scenario import load_scenario\n"
        "from minisim.trace.writer import TraceWriter\n"
        f"sc = load_scenario({str(LOCKDOWN)!r}, {{'duration': '2h'}})\n"
        f"w = TraceWriter(Path({str(out)!r}), sc, seed=0, mode='shared')\n"
        "simulation.run(sc, 0, subscribers=[w])\n"
    )
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-c", script], timeout=120, check=False)
    assert proc.returncode == 0
    part = Path(f"{out}.part")
    assert part.exists() and not out.exists()
    p = run_minisim("recover", part, cwd=tmp_path)
    assert p.returncode == 0, p.stderr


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


def test_names_that_are_no_python_identifiers_reach_the_trace(tmp_path):
    # A learner id is a TOML key ([learners.my-q]) and a person's name any string: the
    # messages keyed by them (/learners/step, the overview's people) must still be written.
    scenario_file = tmp_path / "odd.toml"
    scenario_file.write_text(
        f'extends = "{LOCKDOWN.as_posix()}"\n'
        'duration = "90m"\n'
        "[learners.my-q]\n"
        'kind = "q_learning"\n'
        "[learning]\n"
        'learners = ["my-q", "dyna_q_plus"]\n'
        'acting = "my-q"\n'
        "[[person]]\n"
        'name = "Ana María"\n'
        'visits = ["00:10-00:50"]\n',
        encoding="utf-8",
    )
    scenario = load_scenario(scenario_file)
    result, _ = write_trace(tmp_path / "odd.mcap", scenario, seed=2)
    messages, *_ = read_all(tmp_path / "odd.mcap")
    steps = [m for topic, _, m, _ in messages if topic == "/learners/step"]
    traj = result.robots["robot"].trajectory
    assert len(steps) == len(traj.action) > 0
    for lid in ("my-q", "dyna_q_plus"):
        assert [m[lid]["q_after"] for m in steps] == traj.q_after[lid]
    minutes = [m for topic, _, m, _ in messages if topic == "/overview/minute"]
    assert len(minutes) == 90
    assert set(minutes[0]["people"]) == {p.name for p in scenario.people}
    assert "Ana María" in minutes[0]["people"]
    learner = [m for topic, _, m, _ in messages if topic == "/learners/minute"]
    assert {m["learner"] for m in learner} == {"my-q"}


@pytest.mark.slow
def test_the_writing_process_reads_batches_ahead_up_to_a_bound():
    # The simulation's process must not wait for the writer to finish a batch before it can
    # send the next (both processes' work per batch varies), nor run ahead without limit.
    import multiprocessing as mp
    import threading

    from minisim.trace import writing_process as w

    sending, receiving = mp.Pipe()
    batches = w._read_ahead(receiving)
    batch = bytes(150_000)  # the socket's buffer holds one of these, the reader the rest
    assert w._READ_AHEAD >= 3

    def send(n):
        return threading.Thread(
            target=lambda: [sending.send_bytes(batch) for _ in range(n)], daemon=True
        )

    ahead = send(w._READ_AHEAD + 1)
    ahead.start()
    ahead.join(timeout=30)
    assert not ahead.is_alive()  # sent while nothing was taken
    too_far = send(80)
    too_far.start()
    too_far.join(timeout=2)
    assert too_far.is_alive()  # held back: the reader's queue is full
    assert all(batches() == batch for _ in range(w._READ_AHEAD + 81))
    too_far.join(timeout=30)
    assert not too_far.is_alive()
    sending.send_bytes(b"")
    assert batches() == b""
    sending.close()
