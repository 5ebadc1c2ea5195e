"""The MCAP trace, checked by an independent reader, and the Foxglove layout that views it.

``tests/node/validate.mjs`` opens a trace with Foxglove's own TypeScript MCAP libraries
(``@mcap/core``, ``@mcap/nodejs``, ``@mcap/support``) and ajv, the reader Foxglove and Lichtblick
use, rather than the Python ``mcap`` library the writer is built on. Its tests need ``node`` and
``npm ci --prefix tests/node``; they skip without them (set ``MINISIM_REQUIRE_NODE=1`` to make that
a failure instead). The layout test needs neither.

CONTRACT below is the trace's topic contract (traces/README.md): what the writer must produce and
what the layout may reference.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer

from minisim.model.spaces import BEHAVIOURS, MOTIVATIONS, STATE_LABELS

# Every test here runs Node.js (a process of its own) on a trace.
pytestmark = [pytest.mark.node, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
NODE_DIR = REPO / "tests" / "node"
VALIDATOR = NODE_DIR / "validate.mjs"
LAYOUT = REPO / "traces" / "foxglove-layout.json"

NODE = shutil.which("node")
_node_missing = NODE is None or not (NODE_DIR / "node_modules").is_dir()
if _node_missing and os.environ.get("MINISIM_REQUIRE_NODE") == "1":
    raise RuntimeError("MINISIM_REQUIRE_NODE=1 but node or tests/node/node_modules is missing")
needs_node = pytest.mark.skipif(
    _node_missing, reason="node or tests/node/node_modules missing (npm ci --prefix tests/node)"
)

LEARNERS = ("q_learning", "q_lambda", "dyna_q_plus")

# -- The topic contract ---------------------------------------------------------------------------
# topic -> (schema name, {field: JSON Schema type}). Robot topics (/log included) are prefixed by
# the robot id in twins mode (/dyna_q_plus/drives); the household and learner topics are not.
_N = "number"
_I = "integer"
_S = "string"
_B = "boolean"
OVERVIEW = (
    "minisim.Overview",
    {
        **{k: "object" for k in ("tiredness", "boredom", "social", "knowledge", "wellbeing")},
        **{k: "object" for k in ("share", "with_robot", "people", "perception")},
        "period_s": _N,
        "behaviours": _I,
        "failures": _I,
        "losses": _I,
        "reward": _N,
    },
)
LEARNER_OVERVIEW = (
    "minisim.LearnerOverview",
    {"learner": _S, "period_s": _N, "updates": _I, "temperature": _N, "reward": _N},
)
ROBOT_TOPICS: dict[str, tuple[str, dict[str, str]]] = {
    "/drives": (
        "minisim.Drives",
        {
            **{d: _N for d in ("tiredness", "boredom", "social", "knowledge")},
            **{f"deficit_{d}": _N for d in ("tiredness", "boredom", "social", "knowledge")},
            "wellbeing": _N,
        },
    ),
    "/stimuli": ("minisim.Stimuli", {"user": _N, "music": _N}),
    "/motivations": (
        "minisim.Motivations",
        {
            **{m: _N for m in MOTIVATIONS},
            "dominant": _I,
            "dominant_name": _S,
            "state": _I,
            "state_name": _S,
            "wellbeing": _N,
        },
    ),
    "/perception": (
        "minisim.Perception",
        {"sensor": _S, "perceived": _B, "truth": _B, "error": _S, "user": _B, "music": _B},
    ),
    "/music_player": ("minisim.MusicPlayer", {"on": _B}),
    "/log": (
        "foxglove.Log",
        {"timestamp": "object", "level": _I, "message": _S, "name": _S, "file": _S, "line": _I},
    ),
    "/log/recent": ("minisim.LogRecent", {"lines": "array"}),
    "/behaviour": (
        "minisim.Behaviour",
        {
            "behaviour": _I,
            "behaviour_name": _S,
            "state": _I,
            "state_name": _S,
            "feasible": _B,
            "running": _B,
            "ended": "object",
        },
    ),
    "/overview/minute": OVERVIEW,
    "/overview/hour": OVERVIEW,
    "/last_hour": (
        "minisim.LastHour",
        {"start": _S, "end": _S, "drives": "array", "motivations": "array", "stimuli": "array"},
    ),
}
#: The learners' topics, robot topics too (prefixed in twins mode: each twin has one learner).
LEARNER_ROBOT_TOPICS: dict[str, tuple[str, dict[str, str]]] = {
    "/learners/step": (
        "minisim.LearnersStep",
        {
            "state": _I,
            "state_name": _S,
            "action": _I,
            "action_name": _S,
            "reward": _N,
            "next_state": _I,
        },
    ),
    "/learners/minute": LEARNER_OVERVIEW,
    "/learners/hour": LEARNER_OVERVIEW,
}
HOUSEHOLD_TOPICS: dict[str, tuple[str, dict[str, str]]] = {
    "/household/presence": (
        "minisim.Presence",
        {
            "person": _S,
            "present": _B,
            "count": _I,
            "someone_with_robot": _B,
            "people_with_robot": _S,
        },
    ),
}
#: Nested objects: (schema, field) -> {field: type}.
NESTED: dict[tuple[str, str], dict[str, str]] = {
    ("minisim.Behaviour", "ended"): {
        "behaviour": _I,
        "behaviour_name": _S,
        "state": _I,
        "state_name": _S,
        "next_state": _I,
        "outcome": _S,
        "duration_s": _N,
        "reward": _N,
    },
    **{
        ("minisim.Overview", k): {"mean": _N, "min": _N, "max": _N}
        for k in ("tiredness", "boredom", "social", "knowledge", "wellbeing")
    },
    ("minisim.Overview", "share"): {b: _N for b in (*BEHAVIOURS, "idle")},
    ("minisim.Overview", "with_robot"): {"someone": _N, "count": _N},
    ("minisim.Overview", "perception"): {
        **{k: _N for k in ("user_miss", "user_false", "music_miss", "music_false")},
        "misses": _I,
        "false_detections": _I,
    },
}
LEARNER_UPDATE = {
    "q_before": _N,
    "q_after": _N,
    "alpha": _N,
    "temperature": _N,
    "planning_updates": _I,
}
LEARNER_QTABLE = ("minisim.QTable", {"rows": "array"})
QTABLE_ROW = {"state": _S, **{b: _N for b in BEHAVIOURS}, "greedy": _S, "paper": _S}
LOG_LINE = {"time": _S, "level": _S, "message": _S}
#: A /last_hour point of each series: its clock, then its lossless topic's values.
WINDOW_POINTS = {
    "drives": {
        "clock_h": _N,
        **{d: _N for d in ("tiredness", "boredom", "social", "knowledge")},
        "wellbeing": _N,
    },
    "motivations": {"clock_h": _N, **{m: _N for m in MOTIVATIONS}},
    "stimuli": {"clock_h": _N, "user": _N, "music": _N},
}
# Integer fields that are enums (oneOf {title, const}) and their titles, in const order.
ENUMS: dict[str, dict[str, tuple[str, ...]]] = {
    "minisim.Motivations": {"dominant": MOTIVATIONS, "state": STATE_LABELS},
    "minisim.Behaviour": {"behaviour": BEHAVIOURS, "state": STATE_LABELS},
    "minisim.LearnersStep": {
        "state": STATE_LABELS,
        "action": BEHAVIOURS,
        "next_state": STATE_LABELS,
    },
}


def contract(mode: str = "shared") -> dict[str, tuple[str, dict[str, str]]]:
    """Every topic of a trace and its schema; in twins mode robot topics per learner id."""
    topics: dict[str, tuple[str, dict[str, str]]] = {}
    prefixes = [""] if mode == "shared" else [f"/{learner}" for learner in LEARNERS]
    for prefix in prefixes:
        for topic, spec in (ROBOT_TOPICS | LEARNER_ROBOT_TOPICS).items():
            topics[prefix + topic] = spec
    topics.update(HOUSEHOLD_TOPICS)
    for learner in LEARNERS:
        topics[f"/learner/{learner}/qtable"] = LEARNER_QTABLE
    return topics


# -- Helpers --------------------------------------------------------------------------------------
T0 = int(datetime(2020, 9, 14, 8, 0, tzinfo=UTC).timestamp()) * 10**9  # lockdown-house start
SEC = 10**9


def validate(path: Path) -> tuple[int, dict]:
    proc = subprocess.run(
        [NODE, str(VALIDATOR), str(path)], capture_output=True, text=True, timeout=300, check=False
    )
    lines = proc.stdout.strip().splitlines()
    assert lines, f"validator printed nothing (rc {proc.returncode}): {proc.stderr}"
    report = json.loads(lines[-1])
    return proc.returncode, report


def write_mcap(
    path: Path,
    channels: dict[str, tuple[str, object]],
    messages: list[tuple[str, int, object]],
    *,
    schema_encoding: str = "jsonschema",
    message_encoding: str = "json",
    **writer_options,
) -> Path:
    """A small MCAP file: channels topic -> (schema name, schema dict | bytes | None)."""
    with path.open("wb") as f:
        writer = Writer(f, **{"chunk_size": 2048, **writer_options})
        writer.start(profile="", library="minisim-tests")
        ids = {}
        for topic, (name, schema) in channels.items():
            if schema is None:
                schema_id = 0
            else:
                data = schema if isinstance(schema, bytes) else json.dumps(schema).encode()
                schema_id = writer.register_schema(name, schema_encoding, data)
            ids[topic] = writer.register_channel(topic, message_encoding, schema_id)
        for topic, t, payload in messages:
            data = payload if isinstance(payload, bytes) else json.dumps(payload).encode()
            writer.add_message(ids[topic], t, data, t)
        writer.add_metadata("minisim", {"scenario": "test", "seed": "0"})
        writer.add_attachment(T0, T0, "test.toml", "application/toml", b'name = "test"\n')
        writer.finish()
    return path


def obj(**props) -> dict:
    return {"type": "object", "properties": props}


NUM = {"type": "number"}
DRIVES_SCHEMA = {
    "title": "minisim.Drives",
    **obj(tiredness=NUM, boredom=NUM, wellbeing=NUM),
    "required": ["tiredness", "boredom", "wellbeing"],
}
LEVELS = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
LOG_SCHEMA = {
    "title": "foxglove.Log",
    "type": "object",
    "properties": {
        "timestamp": {
            "type": "object",
            "title": "time",
            "properties": {
                "sec": {"type": "integer", "minimum": 0},
                "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
            },
        },
        "level": {
            "type": "integer",
            "title": "foxglove.LogLevel",
            "oneOf": [{"title": t, "const": i} for i, t in enumerate(LEVELS)],
        },
        "message": {"type": "string"},
        "name": {"type": "string"},
        "file": {"type": "string"},
        "line": {"type": "integer", "minimum": 0},
    },
    "required": ["timestamp", "level", "message", "name", "file", "line"],
}
ROW_SCHEMA = obj(state={"type": "string"}, sleep=NUM, wait=NUM, greedy={"type": "string"})
QTABLE_SCHEMA = {"title": "minisim.QTable", **obj(rows={"type": "array", "items": ROW_SCHEMA})}
PRESENCE_SCHEMA = obj(
    person={"type": "string"}, present={"type": "boolean"}, count={"type": "integer", "minimum": 0}
)


def drives(i: int) -> dict:
    return {"tiredness": float(i), "boredom": 1.5, "wellbeing": 20.0 - i / 10}


def good_channels() -> dict[str, tuple[str, object]]:
    return {
        "/drives": ("minisim.Drives", DRIVES_SCHEMA),
        "/log": ("foxglove.Log", LOG_SCHEMA),
        "/learner/dyna_q_plus/qtable": ("minisim.QTable", QTABLE_SCHEMA),
        "/household/presence": ("minisim.Presence", PRESENCE_SCHEMA),
    }


def good_messages(n: int = 300) -> list[tuple[str, int, object]]:
    messages: list[tuple[str, int, object]] = []
    for i in range(n):
        t = T0 + i * 7 * SEC
        messages.append(("/drives", t, drives(i)))
        if i % 50 == 0:
            row = {"state": "rest|absent|off", "sleep": 1.0, "wait": -0.5, "greedy": "sleep"}
            messages.append(("/learner/dyna_q_plus/qtable", t, {"rows": [row] * 16}))
            stamp = {"sec": t // SEC, "nsec": t % SEC}
            log = {"timestamp": stamp, "level": 2, "message": f"hour {i}", "name": "minisim"}
            messages.append(("/log", t, {**log, "file": "", "line": 0}))
        if i % 30 == 0:
            presence = {"person": "Ana", "present": i % 60 == 0, "count": 1}
            messages.append(("/household/presence", t + 1, presence))
    return messages


# -- The validator: a good file passes, each kind of bad file fails for its own reason ------------
@needs_node
@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.LZ4, None])
def test_good_file_passes(tmp_path, compression):
    options = {"compression": compression or CompressionType.NONE}
    path = write_mcap(tmp_path / "good.mcap", good_channels(), good_messages(), **options)
    rc, report = validate(path)
    assert (rc, report["errors"]) == (0, [])
    assert report["ok"] is True
    assert report["messages"] == len(good_messages())
    assert report["topics"] == {
        "/drives": 300,
        "/log": 6,
        "/learner/dyna_q_plus/qtable": 6,
        "/household/presence": 10,
    }
    assert report["topic_schemas"]["/log"] == "foxglove.Log"
    assert sorted(report["schemas"]) == sorted(name for name, _ in good_channels().values())
    assert report["metadata"] == ["minisim"]
    assert report["metadata_keys"] == {"minisim": ["scenario", "seed"]}
    assert report["attachments"] == ["test.toml"]
    assert report["start_ns"] == T0  # exact: ns timestamps are printed as integers, not floats
    assert report["end_ns"] == T0 + 299 * 7 * SEC
    assert report["chunks"] > 1


def _one_channel(schema: object, payloads: list[object], name: str = "bad.Schema") -> tuple:
    return {"/x": (name, schema)}, [("/x", T0 + i * SEC, p) for i, p in enumerate(payloads)]


BAD_SCHEMAS = {
    "ref": (
        {**obj(a={"$ref": "#/$defs/n"}), "$defs": {"n": NUM}},
        "uses $.properties.a.$ref",
    ),
    "null_type": (obj(a={"type": "null"}), 'type "null" is not supported'),
    "union_type": (obj(a={"type": ["number", "null"]}), "union type"),
    "untyped_property": (obj(a={"description": "anything"}), 'without an explicit "type"'),
    # The verbatim foxglove.Log schema has "level" as an untyped oneOf: give it "type": "integer".
    "untyped_oneof": (
        obj(level={"oneOf": [{"title": "INFO", "const": 2}]}),
        'oneOf without an explicit "type"',
    ),
    "string_oneof": (
        obj(a={"type": "string", "oneOf": [{"title": "x", "const": "x"}]}),
        "oneOf alternatives must all be",
    ),
    "untitled_oneof": (obj(a={"type": "integer", "oneOf": [{"const": 0}]}), "oneOf alternatives"),
    "array_of_arrays": (
        obj(a={"type": "array", "items": {"type": "array", "items": NUM}}),
        "array items need one type",
    ),
    "untyped_items": (obj(a={"type": "array", "items": {}}), "array items need one type"),
    "root_not_object": ({"type": "array", "items": NUM}, 'must have "type": "object"'),
    "nested_untyped": (obj(o=obj(b={})), '$.o.b: property without an explicit "type"'),
    "anyof": (obj(a={"type": "number", "anyOf": [NUM]}), '"anyOf" is not understood'),
    "does_not_compile": (obj(a={"type": "number", "minimum": "zero"}), "does not compile with ajv"),
    "not_json": (b"{not json", "not valid JSON"),
}


@needs_node
@pytest.mark.parametrize("case", sorted(BAD_SCHEMAS))
def test_bad_schema_fails(tmp_path, case):
    schema, expected = BAD_SCHEMAS[case]
    channels, messages = _one_channel(schema, [{"a": 1}])
    rc, report = validate(write_mcap(tmp_path / f"{case}.mcap", channels, messages))
    assert rc == 1 and report["ok"] is False
    assert any(expected in e for e in report["errors"]), report["errors"]


BAD_MESSAGES = {
    "violates_schema": (
        [drives(0), {**drives(1), "tiredness": "high"}],
        "/tiredness must be number",
    ),
    "missing_required": ([{"tiredness": 1.0, "boredom": 2.0}], "must have required property"),
    "nan": ([b'{"tiredness": NaN, "boredom": 1, "wellbeing": 2}'], "not valid JSON"),
    "infinity": ([b'{"tiredness": Infinity, "boredom": 1, "wellbeing": 2}'], "not valid JSON"),
    "not_an_object": ([b"[1, 2]"], "not a JSON object"),
}


@needs_node
@pytest.mark.parametrize("case", sorted(BAD_MESSAGES))
def test_bad_message_fails(tmp_path, case):
    payloads, expected = BAD_MESSAGES[case]
    channels, messages = _one_channel(DRIVES_SCHEMA, payloads, "minisim.Drives")
    rc, report = validate(write_mcap(tmp_path / f"{case}.mcap", channels, messages))
    assert rc == 1 and report["ok"] is False
    assert any(expected in e for e in report["errors"]), report["errors"]


@needs_node
def test_decreasing_log_time_fails(tmp_path):
    times = [0, 5, 3, 7]  # within one chunk
    messages = [("/drives", T0 + t * SEC, drives(t)) for t in times]
    channels = {"/drives": ("minisim.Drives", DRIVES_SCHEMA)}
    rc, report = validate(write_mcap(tmp_path / "decreasing.mcap", channels, messages))
    assert rc == 1
    assert any("log_time decreases in file order" in e for e in report["errors"]), report["errors"]


@needs_node
def test_decreasing_log_time_across_chunks_fails(tmp_path):
    # Each chunk is ordered, but the second starts before the first ends: readMessages() still
    # yields log-time order (it merges chunks), only the file-order pass sees it.
    messages = [("/drives", T0 + t * SEC, drives(t)) for t in range(0, 200)]
    messages += [("/drives", T0 + t * SEC, drives(t)) for t in range(100, 300)]
    channels = {"/drives": ("minisim.Drives", DRIVES_SCHEMA)}
    rc, report = validate(write_mcap(tmp_path / "overlap.mcap", channels, messages))
    assert rc == 1
    assert any("log_time decreases in file order" in e for e in report["errors"]), report["errors"]
    assert report["messages"] == 400


@needs_node
@pytest.mark.parametrize(
    ("options", "expected"),
    [
        ({"message_encoding": "protobuf"}, 'messageEncoding "protobuf", expected "json"'),
        ({"schema_encoding": "ros2msg"}, 'encoding "ros2msg", expected "jsonschema"'),
        ({"use_statistics": False}, "no Statistics record"),
        ({"use_chunking": False}, "no chunk indexes"),
    ],
)
def test_bad_encodings_and_indexes_fail(tmp_path, options, expected):
    channels = {"/drives": ("minisim.Drives", DRIVES_SCHEMA)}
    messages = [("/drives", T0 + i * SEC, drives(i)) for i in range(10)]
    rc, report = validate(write_mcap(tmp_path / "bad.mcap", channels, messages, **options))
    assert rc == 1
    assert any(expected in e for e in report["errors"]), report["errors"]


@needs_node
def test_channel_without_schema_fails(tmp_path):
    channels = {"/drives": ("", None)}
    messages = [("/drives", T0, drives(0))]
    rc, report = validate(write_mcap(tmp_path / "noschema.mcap", channels, messages))
    assert rc == 1
    assert any("has no schema" in e for e in report["errors"]), report["errors"]


@needs_node
def test_truncated_file_fails(tmp_path):
    path = write_mcap(tmp_path / "t.mcap.part", good_channels(), good_messages())
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    rc, report = validate(path)
    assert rc == 1
    assert any("not a readable indexed MCAP" in e for e in report["errors"]), report["errors"]
    assert any("ends before its footer" in e for e in report["errors"]), report["errors"]


@needs_node
def test_missing_file_fails(tmp_path):
    rc, report = validate(tmp_path / "nothing.mcap")
    assert rc == 1
    assert "cannot open" in report["errors"][0]


@needs_node
def test_errors_are_capped(tmp_path):
    channels = {"/drives": ("minisim.Drives", DRIVES_SCHEMA)}
    messages = [("/drives", T0 + i * SEC, {"tiredness": "x"}) for i in range(100)]
    rc, report = validate(write_mcap(tmp_path / "many.mcap", channels, messages))
    assert rc == 1
    assert report["error_count"] == 100
    assert len(report["errors"]) <= 20


# -- The real simulator trace --------------------------------------------------------------------
def _run_minisim(tmp_path: Path, *args: str) -> Path:
    out = tmp_path / "t.mcap"
    cmd = [sys.executable, "-m", "minisim", "run", "scenarios/lockdown-house.toml"]
    cmd += ["--duration", "6h", "--seed", "1", "--quiet", *args, "--out", str(out)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    assert out.exists(), "minisim run wrote no trace"
    return out


def _schemas_by_topic(path: Path) -> dict[str, tuple[str, dict]]:
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return {
        ch.topic: (
            summary.schemas[ch.schema_id].name,
            json.loads(summary.schemas[ch.schema_id].data),
        )
        for ch in summary.channels.values()
    }


def _check_contract(path: Path, report: dict, expected: dict[str, tuple[str, dict[str, str]]]):
    assert report["ok"] is True, report["errors"]
    empty = sorted(t for t in expected if report["topics"].get(t, 0) == 0)
    assert empty == [], f"contract topics without messages: {empty}"
    schemas = _schemas_by_topic(path)
    for topic, (name, fields) in expected.items():
        got_name, schema = schemas[topic]
        assert got_name == name, topic
        props = schema["properties"]
        types = {field: props.get(field, {}).get("type") for field in fields}
        assert types == fields, f"{topic}: field types differ from the contract"
        for field, titles in ENUMS.get(name, {}).items():
            alternatives = [(alt["const"], alt["title"]) for alt in props[field]["oneOf"]]
            assert alternatives == list(enumerate(titles)), f"{topic}.{field} enum"
        for (schema_name, field), nested in NESTED.items():
            if schema_name == name:
                inner = props[field]["properties"]
                assert {k: inner.get(k, {}).get("type") for k in nested} == nested, field
        if name == "minisim.LearnersStep":
            own = [LEARNERS[LEARNERS.index(t)] for t in topic.split("/") if t in LEARNERS]
            for learner in own or LEARNERS:
                inner = props[learner]["properties"]
                assert {k: inner.get(k, {}).get("type") for k in LEARNER_UPDATE} == LEARNER_UPDATE
        if name == "minisim.Overview":
            assert set(props["people"]["properties"]) == {"Ana", "Luis"}, topic
        if name == "minisim.QTable":
            row = props["rows"]["items"]["properties"]
            assert {k: row.get(k, {}).get("type") for k in QTABLE_ROW} == QTABLE_ROW
        if name == "minisim.LogRecent":
            line = props["lines"]["items"]["properties"]
            assert {k: line.get(k, {}).get("type") for k in LOG_LINE} == LOG_LINE
        if name == "minisim.LastHour":
            for series, fields in WINDOW_POINTS.items():
                point = props[series]["items"]["properties"]
                assert {k: point.get(k, {}).get("type") for k in point} == fields, series


@needs_node
def test_simulator_trace_is_valid_and_complete(tmp_path):
    path = _run_minisim(tmp_path)
    rc, report = validate(path)
    assert rc == 0, report["errors"]
    _check_contract(path, report, contract("shared"))
    assert T0 <= report["start_ns"] < T0 + 60 * SEC
    assert T0 + 6 * 3600 * SEC - 600 * SEC <= report["end_ns"] <= T0 + 6 * 3600 * SEC
    assert "minisim" in report["metadata"]
    keys = set(report["metadata_keys"]["minisim"])
    assert {"scenario", "seed", "mode", "minisim_version", "scenario_text"} <= keys
    assert report["attachments"], "the scenario file is not attached"


@needs_node
def test_simulator_twins_trace_is_valid_and_complete(tmp_path):
    path = _run_minisim(tmp_path, "--mode", "twins")
    rc, report = validate(path)
    assert rc == 0, report["errors"]
    _check_contract(path, report, contract("twins"))


# -- The layout ----------------------------------------------------------------------------------
# traces/foxglove-layout.json: one Tab panel, "Overview" (whole run, from the overview topics) and
# "Detail" (the lossless topics, to zoom in). A user script splits a Q table in two Tables.
SCRIPT_PREFIX = "/studio_script/"
PANEL_KINDS = {"Plot", "StateTransitions", "Table", "Tab"}
#: What the Overview tab may read: the coarse topics (and the household's ~100 messages in five
#: days), so it fills in seconds even on a five-day trace.
OVERVIEW_TOPICS = {"/overview/hour", "/learners/hour", "/household/presence"}
TABLE_PAGE = 10  # Lichtblick's Table shows 10 rows per page (a React state, not a setting)


def _layout() -> dict:
    return json.loads(LAYOUT.read_text(encoding="utf-8"))


def test_the_shipped_layout_is_the_one_its_script_writes():
    """traces/make_layout.py is the layout's source: the shipped JSON must be its output."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_layout", REPO / "traces" / "make_layout.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert json.dumps(module.build(), indent=2) + "\n" == LAYOUT.read_text(encoding="utf-8")


def _leaves(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert isinstance(node, dict), node
    assert node.get("direction") in ("row", "column"), node
    split = node.get("splitPercentage", 50)
    assert isinstance(split, int | float) and 0 < split < 100, node
    return _leaves(node["first"]) + _leaves(node["second"])


def _tabs(layout: dict) -> dict[str, list[str]]:
    """Tab title -> the panel ids in it (the layout is one Tab panel)."""
    assert isinstance(layout["layout"], str) and layout["layout"].startswith("Tab!")
    tab = layout["configById"][layout["layout"]]
    return {t["title"]: _leaves(t["layout"]) for t in tab["tabs"]}


def _panel_paths(panel_id: str, config: dict) -> list[str]:
    """The message paths (or topics) a panel reads."""
    kind = panel_id.split("!")[0]
    if kind in ("Plot", "StateTransitions"):
        assert config["paths"], panel_id
        for path in config["paths"]:
            assert path["timestampMethod"] == "receiveTime", panel_id
            assert path.get("enabled", True) is True, panel_id
        return [path["value"] for path in config["paths"]]
    if kind == "Table":
        return [config["topicPath"]]
    return []


def _layout_paths(layout: dict) -> list[tuple[str, str]]:
    return [
        (panel_id, ref)
        for panel_id, config in layout["configById"].items()
        for ref in _panel_paths(panel_id, config)
    ]


def _scripts(layout: dict) -> dict[str, dict]:
    """User-script output topic -> {inputs, fields: {name: (start, end)}, row_type: [fields]}."""
    import re

    out = {}
    for script in layout["userNodes"].values():
        src = script["sourceCode"]
        output = re.search(r'export const output = "([^"]+)";', src).group(1)
        inputs = re.search(r"export const inputs = \[([^\]]*)\];", src).group(1)
        row = re.search(r"type Row = \{([^}]*)\};", src).group(1)
        out[output] = {
            "inputs": re.findall(r'"([^"]+)"', inputs),
            "fields": {
                name: (int(a), int(b))
                for name, a, b in re.findall(r"(\w+): rows\.slice\((\d+), (\d+)\)", src)
            },
            "row_type": re.findall(r"(\w+): (?:string|number);", row),
        }
    return out


def _resolve(message: dict, field_path: str) -> list:
    """A plain `.a.b` message path on a decoded message ([] where a field is missing); `a[:].b`
    gives one list: the field of every item of the array."""
    if "[:]." in field_path:
        array, _, field = field_path.partition("[:].")
        items = message.get(array)
        if not isinstance(items, list) or any(field not in item for item in items):
            return []
        return [[item[field] for item in items]]
    value = message
    for name in field_path.split("."):
        if not isinstance(value, dict) or name not in value:
            return []
        value = value[name]
    return [value]


def test_layout_is_importable_and_matches_the_contract():
    layout = _layout()
    assert set(layout) >= {"configById", "layout", "globalVariables", "userNodes", "playbackConfig"}
    tabs = _tabs(layout)
    assert list(tabs) == ["Overview", "Detail"], "the Overview tab is the one open on import"
    assert layout["configById"][layout["layout"]]["activeTabIdx"] == 0
    leaves = [leaf for ids in tabs.values() for leaf in ids]
    assert len(leaves) == len(set(leaves)), "a panel appears twice"
    assert sorted([layout["layout"], *leaves]) == sorted(layout["configById"]), "unused configs"
    assert {leaf.split("!")[0] for leaf in leaves} == PANEL_KINDS - {"Tab"}
    for panel_id, config in layout["configById"].items():
        assert panel_id.split("!")[0] in PANEL_KINDS, panel_id
        if not panel_id.startswith("Tab!"):
            title = config["lichtblickPanelTitle"]
            assert title and config["foxglovePanelTitle"] == title, panel_id
        if panel_id.startswith("Plot!"):
            # "top" makes the legend sidebarDimension px high: it hid wellbeing at 1920x1080
            assert config["legendDisplay"] in ("left", "none"), panel_id
            assert "followingViewWidth" not in config, f"{panel_id}: stale after a paused seek"
            if config["xAxisVal"] == "currentCustom":
                # The latest message's arrays: x and every y in the same array of one topic.
                x = config["xAxisPath"]["value"]
                assert x.endswith("[:].clock_h") and not config["isSynced"], panel_id
                array = x.rpartition(".")[0]
                assert all(p["value"].rpartition(".")[0] == array for p in config["paths"])
            else:
                assert config["xAxisVal"] == "timestamp" and config["isSynced"], panel_id
        if panel_id.startswith("StateTransitions!"):
            assert config["isSynced"], panel_id

    topics = contract("shared")
    scripts = _scripts(layout)
    for output, script in scripts.items():
        assert output.startswith(SCRIPT_PREFIX), output
        assert all(t in topics for t in script["inputs"]), script["inputs"]
        assert script["row_type"] == list(QTABLE_ROW_ORDER), "the script's Row type"
    for panel_id, ref in _layout_paths(layout):
        topic, _, field_path = ref.partition(".")
        assert field_path and "{" not in ref, f"{panel_id}: {ref}"
        if "[" in ref:  # only a /last_hour series' array: series[:].field
            series, _, field = field_path.partition("[:].")
            assert topic == "/last_hour" and field in WINDOW_POINTS[series], f"{panel_id}: {ref}"
            continue
        if topic.startswith(SCRIPT_PREFIX):
            assert field_path in scripts[topic]["fields"], f"{panel_id}: {ref}"
            continue
        assert topic in topics, f"{panel_id}: {topic} is not a contract topic"
        name, fields = topics[topic]
        first, _, rest = field_path.partition(".")
        assert first in fields, f"{panel_id}: {ref} is not a contract field"
        if rest:
            nested = NESTED.get((name, first), {})
            assert rest.split(".")[0] in nested, f"{panel_id}: {ref} is not a contract field"

    # The Overview tab reads only the coarse topics; the Detail tab has the lossless ones.
    configs = layout["configById"]
    overview_reads = {
        ref.partition(".")[0] for i in tabs["Overview"] for ref in _panel_paths(i, configs[i])
    }
    script_inputs = {t for s in scripts.values() for t in s["inputs"]}
    assert overview_reads - set(scripts) <= OVERVIEW_TOPICS
    assert overview_reads & set(scripts), "the Q table is on the Overview tab"
    assert script_inputs == {"/learner/dyna_q_plus/qtable"}
    overview = {ref for i in tabs["Overview"] for ref in _panel_paths(i, configs[i])}
    assert {"/overview/hour.wellbeing.mean", "/overview/hour.wellbeing.min"} <= overview
    assert {"/overview/hour.wellbeing.max", "/learners/hour.temperature"} <= overview
    assert {f"/overview/hour.share.{b}" for b in (*BEHAVIOURS, "idle")} <= overview
    assert {"/overview/hour.failures", "/overview/hour.losses"} <= overview
    assert "/overview/hour.with_robot.someone" in overview
    assert {ref for ref in overview if ref.startswith("/household/presence")}

    # The Detail tab: its plots read one /last_hour message at a time (not the whole run's
    # lossless topics), its bands follow the same hour up to the current time.
    detail = {i: [r for r in _panel_paths(i, configs[i])] for i in tabs["Detail"]}
    for plot_id, series in (
        ("drives", "drives"),
        ("motivations", "motivations"),
        ("stimuli", "stimuli"),
    ):
        fields = [f for f in WINDOW_POINTS[series] if f != "clock_h"]
        assert detail[f"Plot!{plot_id}"] == [f"/last_hour.{series}[:].{f}" for f in fields]
        assert configs[f"Plot!{plot_id}"]["xAxisVal"] == "currentCustom"
    assert configs["StateTransitions!behaviour"]["xAxisRange"] == 3600
    assert detail["StateTransitions!behaviour"] == [
        "/behaviour.behaviour_name",
        "/motivations.dominant_name",
        "/household/presence.someone_with_robot",
        "/perception.user",
    ]
    assert detail["Table!log"] == ["/log/recent.lines"]


#: The Q table's row fields in the order the writer puts them (the Table's column order).
QTABLE_ROW_ORDER = ("state", "greedy", "paper", *BEHAVIOURS)


def test_layout_paths_resolve_in_a_real_trace(tmp_path):
    """Every panel of the layout finds data of the right kind in a real trace, the Tables fit one
    page, and the state bands reach the end of the run."""
    from mcap.reader import make_reader

    path = _run_minisim(tmp_path)
    messages: dict[str, list[tuple[int, dict]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f)
        end_ns = reader.get_summary().statistics.message_end_time
        for _, channel, message in reader.iter_messages():
            messages.setdefault(channel.topic, []).append(
                (message.log_time, json.loads(message.data))
            )
    layout = _layout()
    scripts = _scripts(layout)
    # The user script's output, computed as the script does
    for output, script in scripts.items():
        (source,) = script["inputs"]
        messages[output] = [
            (t, {name: msg["rows"][a:b] for name, (a, b) in script["fields"].items()})
            for t, msg in messages[source]
        ]
        rows = messages[source][-1][1]["rows"]
        assert [r["state"] for r in rows] == list(STATE_LABELS)
        assert all(tuple(r) == QTABLE_ROW_ORDER for r in rows), "state, greedy, paper first"
        halves = [rows[a:b] for a, b in script["fields"].values()]
        assert [r for half in halves for r in half] == rows, "the halves hold all 16 states"

    for panel_id, ref in _layout_paths(layout):
        kind = panel_id.split("!")[0]
        topic, _, field_path = ref.partition(".")
        assert messages.get(topic), f"{panel_id}: no messages on {topic}"
        values = [v for _, msg in messages[topic] for v in _resolve(msg, field_path)]
        assert len(values) == len(messages[topic]), f"{panel_id}: {ref} missing in messages"
        if kind == "Plot" and "[:]" in ref:
            # Each message's array: as long as its x array, numbers, and seldom empty.
            x_path = layout["configById"][panel_id]["xAxisPath"]["value"].partition(".")[2]
            xs = [v for _, msg in messages[topic] for v in _resolve(msg, x_path)]
            assert [len(v) for v in values] == [len(x) for x in xs], ref
            assert all(isinstance(y, int | float) for v in values for y in v), ref
            assert sum(1 for v in values if v) >= 0.9 * len(values), f"{ref}: mostly empty"
        elif kind == "Plot":
            assert all(isinstance(v, int | float) and not isinstance(v, bool) for v in values), ref
        elif kind == "StateTransitions":
            assert all(isinstance(v, str | bool | int) for v in values), ref
            assert len(set(values)) >= 2, f"{panel_id}: {ref} never changes in 6 h"
            if topic in ("/household/presence", "/perception"):
                assert messages[topic][-1][0] == end_ns, f"{ref}: band stops before the end"
        elif kind == "Table":
            assert all(isinstance(v, list) and v for v in values), ref
            assert max(len(v) for v in values) <= TABLE_PAGE, f"{ref}: more than one page"
            assert all(isinstance(row, dict) for v in values for row in v), ref
