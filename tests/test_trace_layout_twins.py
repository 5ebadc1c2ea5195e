"""traces/foxglove-layout-twins.json, the learners side by side for a twins trace: it is its
script's output, every panel reads a topic of a real twins trace and finds data of its kind
there, each tab reads what its span needs (the hour lane; one /<id>/last_hour message), and the
user script's greedy policies are each learner's own (computed here as the script does)."""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from layout_helpers import _layout_paths, _panel_paths, _resolve, _tabs

from minisim.model.spaces import BEHAVIOURS, PAPER_POLICY, STATE_LABELS

REPO = Path(__file__).resolve().parent.parent
LAYOUT = REPO / "traces" / "foxglove-layout-twins.json"
LEARNERS = ("q_learning", "q_lambda", "dyna_q_plus")


def _script():
    spec = importlib.util.spec_from_file_location(
        "make_layout_twins", REPO / "traces" / "make_layout_twins.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_shipped_twins_layout_is_the_one_its_script_writes():
    module = _script()
    text = json.dumps(module.build(), indent=2, ensure_ascii=False) + "\n"
    assert text == LAYOUT.read_text(encoding="utf-8")


def test_each_tab_reads_what_its_span_needs():
    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    tabs, configs = _tabs(layout), layout["configById"]
    assert list(tabs) == ["Compare", "Detail"]
    compare = {r.partition(".")[0] for i in tabs["Compare"] for r in _panel_paths(i, configs[i])}
    hour = {f"/{lid}/overview/hour" for lid in LEARNERS} | {
        f"/{lid}/learners/hour" for lid in LEARNERS
    }
    assert compare == hour | {"/household/presence", "/studio_script/greedy_policies"}
    for panel in tabs["Detail"]:
        cfg = configs[panel]
        if panel.startswith("Plot!"):  # one message at a time, x and y from the same array
            assert cfg["xAxisVal"] == "currentCustom" and not cfg["isSynced"]
            array = cfg["xAxisPath"]["value"].rpartition(".")[0]
            assert array.endswith("/last_hour.drives[:]")
            assert all(p["value"].rpartition(".")[0] == array for p in cfg["paths"])
        else:
            assert cfg["xAxisRange"] == 3600  # the bands follow the hour before now
    (script,) = layout["userNodes"].values()
    for lid in LEARNERS:
        assert f'"/learner/{lid}/qtable"' in script["sourceCode"]


@pytest.mark.slow
def test_every_twins_panel_finds_its_data_and_the_policies_are_each_learners(tmp_path):
    from mcap.reader import make_reader

    out = tmp_path / "twins.mcap"
    cmd = [sys.executable, "-m", "minisim", "run", "scenarios/lockdown-house.toml", "--mode"]
    cmd += ["twins", "--duration", "6h", "--seed", "1", "--quiet", "--out", str(out)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    messages: dict[str, list[dict]] = {}
    with out.open("rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            messages.setdefault(channel.topic, []).append(json.loads(message.data))

    # The user script, as it computes: each state's greedy action from each learner's latest
    # table, and the paper's, in two halves of 8.
    latest = {lid: messages[f"/learner/{lid}/qtable"][-1]["rows"] for lid in LEARNERS}
    rows = [
        {
            "state": r["state"],
            "paper": r["paper"],
            **{lid: latest[lid][i]["greedy"] for lid in LEARNERS},
        }
        for i, r in enumerate(latest[LEARNERS[0]])
    ]
    assert [r["state"] for r in rows] == list(STATE_LABELS)
    assert [r["paper"] for r in rows] == [BEHAVIOURS[b] for b in PAPER_POLICY]
    assert all(r[lid] in BEHAVIOURS for r in rows for lid in LEARNERS)
    messages["/studio_script/greedy_policies"] = [
        {"rest_and_play": rows[:8], "socialise_and_learn": rows[8:]}
    ]

    layout = json.loads(LAYOUT.read_text(encoding="utf-8"))
    for panel_id, ref in _layout_paths(layout):
        topic, _, field_path = ref.partition(".")
        assert messages.get(topic), f"{panel_id}: no messages on {topic}"
        values = [v for msg in messages[topic] for v in _resolve(msg, field_path)]
        assert values, f"{panel_id}: {ref} resolves to nothing"
        kind = panel_id.split("!")[0]
        if kind == "Plot" and "[:]" in ref:
            assert all(isinstance(y, int | float) for v in values for y in v), ref
            assert sum(1 for v in values if v) >= 0.9 * len(values), ref
        elif kind == "Plot":
            assert all(isinstance(v, int | float) and not isinstance(v, bool) for v in values)
        elif kind == "StateTransitions":
            assert len(set(values)) >= 2, f"{panel_id}: {ref} never changes in 6 h"
        elif kind == "Table":
            assert all(isinstance(v, list) and 0 < len(v) <= 10 for v in values), ref
