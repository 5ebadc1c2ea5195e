"""Topic names and their JSON Schemas (the trace's contract; ``traces/README.md`` lists it).

Lichtblick drops a whole channel whose schema uses ``$ref``, ``null`` or union types, or has a
property without an explicit ``type``: every schema here is plain typed properties, and
enumerations are ``oneOf`` lists of ``{title, const}`` so the State Transitions panel labels them.
"""

from __future__ import annotations

from typing import Any

from minisim.spaces import BEHAVIOURS, DRIVES, MOTIVATIONS, STATE_LABELS

NUMBER = {"type": "number"}
INTEGER = {"type": "integer"}
STRING = {"type": "string"}
BOOLEAN = {"type": "boolean"}


def enum(labels: tuple[str, ...] | list[str]) -> dict[str, Any]:
    """An integer enumeration labelled for Foxglove."""
    return {
        "type": "integer",
        "oneOf": [{"title": label, "const": i} for i, label in enumerate(labels)],
    }


def _object(title: str, description: str, properties: dict[str, Any]) -> dict[str, Any]:
    return {
        "title": title,
        "description": description,
        "type": "object",
        "properties": properties,
    }


STATE = enum(STATE_LABELS)
BEHAVIOUR = enum(BEHAVIOURS)

DRIVES_SCHEMA = _object(
    "minisim.Drives",
    "The four biological variables, their deficits and the wellbeing (Eq. 10), logged at every "
    "change of slope: linear interpolation between messages gives every tick's value.",
    {
        **{name: NUMBER for name in DRIVES},
        **{f"deficit_{name}": NUMBER for name in DRIVES},
        "wellbeing": NUMBER,
    },
)
STIMULI_SCHEMA = _object(
    "minisim.Stimuli",
    "Stimulus intensities (0..100), logged at every change of slope.",
    {"user": NUMBER, "music": NUMBER},
)
MOTIVATIONS_SCHEMA = _object(
    "minisim.Motivations",
    "Motivation intensities (Eq. 7) and the dominant one at each decision point (D-3).",
    {
        **{name: NUMBER for name in MOTIVATIONS},
        "dominant": enum(MOTIVATIONS),
        "dominant_name": STRING,
        "state": STATE,
        "state_name": STRING,
        "wellbeing": NUMBER,
    },
)
PRESENCE_SCHEMA = _object(
    "minisim.Presence",
    "Who is truly with the robot: one message per arrival or departure.",
    {
        "person": STRING,
        "present": BOOLEAN,
        "count": INTEGER,
        "someone_with_robot": BOOLEAN,
        "people_with_robot": STRING,
    },
)
PERCEPTION_SCHEMA = _object(
    "minisim.Perception",
    "A change of what a sensor perceives; error is 'miss', 'false' or '' (docs/model.md §10).",
    {
        "sensor": STRING,
        "perceived": BOOLEAN,
        "truth": BOOLEAN,
        "error": STRING,
        "user": BOOLEAN,
        "music": BOOLEAN,
    },
)
MUSIC_SCHEMA = _object(
    "minisim.MusicPlayer", "The music player switched on or off (D-7).", {"on": BOOLEAN}
)
BEHAVIOUR_SCHEMA = _object(
    "minisim.Behaviour",
    "A behaviour's start (outcome 'running') and end (success, failed at start, lost mid-way; "
    "D-6), with its duration and reward (Eq. 9). next_state is -1 at the start.",
    {
        "event": STRING,
        "behaviour": BEHAVIOUR,
        "behaviour_name": STRING,
        "state": STATE,
        "state_name": STRING,
        "feasible": BOOLEAN,
        "outcome": STRING,
        "duration_s": NUMBER,
        "reward": NUMBER,
        "next_state": INTEGER,
    },
)
LEARNER_STEP_SCHEMA = _object(
    "minisim.LearnerStep",
    "One real update of a learner: Q(state, action) before and after (after planning, for "
    "Dyna-Q+), the step size, the temperature it chose with (0: not Boltzmann) and how many "
    "planning backups followed.",
    {
        "state": STATE,
        "action": BEHAVIOUR,
        "action_name": STRING,
        "reward": NUMBER,
        "next_state": STATE,
        "q_before": NUMBER,
        "q_after": NUMBER,
        "alpha": NUMBER,
        "temperature": NUMBER,
        "planning_updates": INTEGER,
    },
)
QTABLE_SCHEMA = _object(
    "minisim.QTable",
    "A learner's whole Q table, one row per state with its greedy and the paper's action.",
    {
        "rows": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {
                    "state": STRING,
                    **{name: NUMBER for name in BEHAVIOURS},
                    "greedy": STRING,
                    "paper": STRING,
                },
            },
        }
    },
)
LOG_LEVELS = ("UNKNOWN", "DEBUG", "INFO", "WARNING", "ERROR", "FATAL")
LOG_SCHEMA = {
    "title": "foxglove.Log",
    "description": "A log message",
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
        "level": {"title": "foxglove.LogLevel", **enum(LOG_LEVELS)},
        "message": STRING,
        "name": STRING,
        "file": STRING,
        "line": {"type": "integer", "minimum": 0},
    },
}
INFO, WARNING = 2, 3

#: Robot topics (prefixed by ``/<robot id>`` in twins mode) and their schemas.
ROBOT_TOPICS: dict[str, dict[str, Any]] = {
    "/drives": DRIVES_SCHEMA,
    "/stimuli": STIMULI_SCHEMA,
    "/motivations": MOTIVATIONS_SCHEMA,
    "/perception": PERCEPTION_SCHEMA,
    "/music_player": MUSIC_SCHEMA,
    "/behaviour": BEHAVIOUR_SCHEMA,
    "/log": LOG_SCHEMA,
}
PRESENCE_TOPIC = "/household/presence"


def robot_topic(mode: str, robot: str, topic: str) -> str:
    """``/drives`` in shared mode, ``/<robot>/drives`` in twins mode."""
    return topic if mode == "shared" else f"/{robot}{topic}"


def learner_topic(learner: str, what: str) -> str:
    """``/learner/<id>/step`` or ``/learner/<id>/qtable``."""
    return f"/learner/{learner}/{what}"
