"""The MCAP trace, checked by an independent reader.

``tests/node/validate.mjs`` opens a trace with Foxglove's own TypeScript MCAP libraries
(``@mcap/core``, ``@mcap/nodejs``, ``@mcap/support``) and ajv, the reader Foxglove and Lichtblick
use, rather than the Python ``mcap`` library the writer is built on. Its tests need ``node`` and
``npm ci --prefix tests/node``; they skip without them (set ``MINISIM_REQUIRE_NODE=1`` to make that
a failure instead).

Small files written here pass, or fail for their own reasons; real simulator traces are checked
against the trace's topic contract (tests/trace_contract.py, traces/README.md).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from datetime import UTC, datetime
from pathlib import Path

import pytest
from mcap.writer import CompressionType, Writer
from trace_contract import (
    ENUMS,
    LEARNER_UPDATE,
    LEARNERS,
    LOG_LINE,
    NESTED,
    QTABLE_ROW,
    REPO,
    WINDOW_POINTS,
    _run_minisim,
    contract,
)

# Every test here runs Node.js (a process of its own) on a trace.
pytestmark = [pytest.mark.node, pytest.mark.slow]

NODE_DIR = REPO / "tests" / "node"
VALIDATOR = NODE_DIR / "validate.mjs"

NODE = shutil.which("node")
_node_missing = NODE is None or not (NODE_DIR / "node_modules").is_dir()
if _node_missing and os.environ.get("MINISIM_REQUIRE_NODE") == "1":
    raise RuntimeError("MINISIM_REQUIRE_NODE=1 but node or tests/node/node_modules is missing")
needs_node = pytest.mark.skipif(
    _node_missing, reason="node or tests/node/node_modules missing (npm ci --prefix tests/node)"
)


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
