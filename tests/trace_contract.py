"""The trace's topic contract (traces/README.md): what the writer must produce and what the
layout may reference, for test_trace_node.py and test_trace_layout.py; and a real 6-hour trace
(``minisim run``) to check them on."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from minisim.model.spaces import BEHAVIOURS, MOTIVATIONS, STATE_LABELS

REPO = Path(__file__).resolve().parents[1]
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


def _run_minisim(tmp_path: Path, *args: str) -> Path:
    out = tmp_path / "t.mcap"
    cmd = [sys.executable, "-m", "minisim", "run", "scenarios/lockdown-house.toml"]
    cmd += ["--duration", "6h", "--seed", "1", "--quiet", *args, "--out", str(out)]
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True, timeout=600, check=False)
    assert proc.returncode == 0, proc.stderr
    assert out.exists(), "minisim run wrote no trace"
    return out
