"""The Foxglove layout (traces/foxglove-layout.json): it is its script's output, it reads only
the trace contract's topics and fields (the Overview tab only the coarse ones), and every panel
finds data of its kind in a real trace."""

from __future__ import annotations

import json

import pytest
from layout_helpers import _layout_paths, _panel_paths, _resolve, _tabs
from trace_contract import NESTED, REPO, WINDOW_POINTS, _run_minisim, contract

from minisim.model.spaces import BEHAVIOURS, STATE_LABELS

# The tiers of the Node reader's tests, test_trace_node.py: one test here runs minisim.
pytestmark = [pytest.mark.node, pytest.mark.slow]

LAYOUT = REPO / "traces" / "foxglove-layout.json"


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
