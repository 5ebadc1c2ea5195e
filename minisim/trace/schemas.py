"""Topic names and their JSON Schemas (the trace's contract; ``traces/README.md`` lists it).

Lichtblick drops a whole channel whose schema uses ``$ref``, ``null`` or union types, or has a
property without an explicit ``type``: every schema here is plain typed properties, and
enumerations are ``oneOf`` lists of ``{title, const}`` so the State Transitions panel labels them.
"""

from __future__ import annotations

from typing import Any

from minisim.model.spaces import BEHAVIOURS, DRIVES, MOTIVATIONS, STATE_LABELS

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


#: A ``/last_hour`` point of each series: the lossless message's values (its first fields).
LAST_HOUR_POINTS = {
    kind: _object(f"minisim.LastHour.{kind}", "", {name: NUMBER for name in fields})
    for kind, fields in (
        ("drives", (*DRIVES, "wellbeing")),
        ("motivations", MOTIVATIONS),
        ("stimuli", ("user", "music")),
    )
}
LAST_HOUR_SCHEMA = _object(
    "minisim.LastHour",
    "The lossless drives, motivations and stimuli of the hour before this message (one every "
    "ten simulated minutes), for a plot of the arrays (Lichtblick's current custom x axis) "
    "that shows the hour around any time without loading the run. clock_h: the wall-clock "
    "hour of the window's first day (14.5 is 14:30; past 24 after midnight).",
    {
        "start": STRING,
        "end": STRING,
        **{
            kind: {
                "type": "array",
                "items": {
                    "type": "object",
                    "properties": {"clock_h": NUMBER, **point["properties"]},
                },
            }
            for kind, point in LAST_HOUR_POINTS.items()
        },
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
_ENDED = {
    "type": "object",
    "description": "The behaviour that ended at this instant (behaviour -1, outcome '' if none).",
    "properties": {
        "behaviour": INTEGER,
        "behaviour_name": STRING,
        "state": INTEGER,
        "state_name": STRING,
        "next_state": INTEGER,
        "outcome": STRING,
        "duration_s": NUMBER,
        "reward": NUMBER,
    },
}
BEHAVIOUR_SCHEMA = _object(
    "minisim.Behaviour",
    "One message per decision: the behaviour that starts now (running from here on; running is "
    "false only on a last message whose behaviour ended with nothing after it) and, in 'ended', "
    "the one that ended at the same instant: its outcome (success, failed at start, lost "
    "mid-way; D-6), duration (it started duration_s earlier), reward (Eq. 9) and next state.",
    {
        "behaviour": BEHAVIOUR,
        "behaviour_name": STRING,
        "state": STATE,
        "state_name": STRING,
        "feasible": BOOLEAN,
        "running": BOOLEAN,
        "ended": _ENDED,
    },
)
UPDATE_SCHEMA = {
    "type": "object",
    "properties": {
        "q_before": NUMBER,
        "q_after": NUMBER,
        "alpha": NUMBER,
        "temperature": NUMBER,
        "planning_updates": INTEGER,
    },
}


#: The /learners/step message's own keys, beside one key per learner id (so no learner id may
#: be one of them: the scenario loader says so).
STEP_KEYS = ("state", "state_name", "action", "action_name", "reward", "next_state")


def learners_step_schema(learners: list[str]) -> dict[str, Any]:
    """One message per decision with every learner's real update of the same transition."""
    return _object(
        "minisim.LearnersStep",
        "The transition every learner learnt from at a decision (state, action, Eq. 9 reward, "
        "next state) and, per learner, Q(state, action) before and after (after planning, for "
        "Dyna-Q+), the step size, the temperature it chose with (0: not Boltzmann) and how many "
        "planning backups followed.",
        {
            **dict(zip(STEP_KEYS, (STATE, STRING, BEHAVIOUR, STRING, NUMBER, STATE), strict=True)),
            **{lid: UPDATE_SCHEMA for lid in learners},
        },
    )


_STATS = {
    "type": "object",
    "properties": {"mean": NUMBER, "min": NUMBER, "max": NUMBER},
}


def overview_schema(people: list[str]) -> dict[str, Any]:
    """A period of one robot's life (minisim.trace.overview)."""
    return _object(
        "minisim.Overview",
        "One period (a simulated minute or hour) of the robot's life, stamped at its end: "
        "time-weighted mean, min and max of each drive and of the wellbeing over the exact "
        "piecewise-linear paths, the share of time in each behaviour (idle: none runs), the "
        "behaviours that ended in it with their failures, losses and mean Eq. 9 reward, the "
        "share of time someone was with the robot, the mean number with it and each person's "
        "share, and the shares of time each sensor missed or invented what is there.",
        {
            "period_s": NUMBER,
            **{name: _STATS for name in (*DRIVES, "wellbeing")},
            "share": {
                "type": "object",
                "properties": {name: NUMBER for name in (*BEHAVIOURS, "idle")},
            },
            "behaviours": INTEGER,
            "failures": INTEGER,
            "losses": INTEGER,
            "reward": NUMBER,
            "with_robot": {
                "type": "object",
                "properties": {"someone": NUMBER, "count": NUMBER},
            },
            "people": {"type": "object", "properties": {p: NUMBER for p in people}},
            "perception": {
                "type": "object",
                "properties": {
                    "user_miss": NUMBER,
                    "user_false": NUMBER,
                    "music_miss": NUMBER,
                    "music_false": NUMBER,
                    "misses": INTEGER,
                    "false_detections": INTEGER,
                },
            },
        },
    )


LEARNERS_OVERVIEW_SCHEMA = _object(
    "minisim.LearnerOverview",
    "One period of the acting learner (its id in 'learner'): how many real updates it made, "
    "their mean Boltzmann temperature (0: not Boltzmann) and mean Eq. 9 reward. A period "
    "without updates has no message.",
    {
        "learner": STRING,
        "period_s": NUMBER,
        "updates": INTEGER,
        "temperature": NUMBER,
        "reward": NUMBER,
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
                    "greedy": STRING,
                    "paper": STRING,
                    **{name: NUMBER for name in BEHAVIOURS},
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
#: How many log lines ``/log/recent`` holds: one page of a Table panel (it shows 10 rows).
RECENT_LINES = 10
LOG_RECENT_SCHEMA = _object(
    "minisim.LogRecent",
    "The latest log lines, newest first: what a viewer shows at any seek (a Log panel only "
    "builds its history while playing).",
    {
        "lines": {
            "type": "array",
            "items": {
                "type": "object",
                "properties": {"time": STRING, "level": STRING, "message": STRING},
            },
        }
    },
)

#: Robot topics, prefixed by ``/<robot id>`` in twins mode (``/log`` too).
DRIVES_TOPIC, STIMULI_TOPIC, MOTIVATIONS_TOPIC = "/drives", "/stimuli", "/motivations"
PERCEPTION_TOPIC, MUSIC_TOPIC, BEHAVIOUR_TOPIC = "/perception", "/music_player", "/behaviour"
LOG_TOPIC, LEARNERS_STEP_TOPIC = "/log", "/learners/step"
LOG_RECENT_TOPIC = "/log/recent"
OVERVIEW_TOPICS = {"minute": "/overview/minute", "hour": "/overview/hour"}
LEARNERS_OVERVIEW_TOPICS = {"minute": "/learners/minute", "hour": "/learners/hour"}
PRESENCE_TOPIC = "/household/presence"
LAST_HOUR_TOPIC = "/last_hour"

#: The file's lanes (:mod:`.mcapfile`): each fills chunks of its own, so a viewer showing one
#: zoom level reads that lane's chunks only (the Overview tab: the hour lane, about 1 % of a
#: five-day trace). Everything not named here is in the detail lane.
DETAIL_LANE, HOUR_LANE, MINUTE_LANE, WINDOW_LANE = 0, 1, 2, 3
_LANE_SUFFIXES = (
    (OVERVIEW_TOPICS["hour"], HOUR_LANE),
    (LEARNERS_OVERVIEW_TOPICS["hour"], HOUR_LANE),
    (PRESENCE_TOPIC, HOUR_LANE),
    (OVERVIEW_TOPICS["minute"], MINUTE_LANE),
    (LEARNERS_OVERVIEW_TOPICS["minute"], MINUTE_LANE),
    (LAST_HOUR_TOPIC, WINDOW_LANE),
)


def lane(topic: str) -> int:
    """The lane of ``topic``, in either mode (a twins topic ends with the shared one)."""
    for suffix, number in _LANE_SUFFIXES:
        if topic.endswith(suffix):
            return number
    return DETAIL_LANE


def robot_topic(mode: str, robot: str, topic: str) -> str:
    """``/drives`` in shared mode, ``/<robot>/drives`` in twins mode."""
    return topic if mode == "shared" else f"/{robot}{topic}"


def learner_topic(learner: str, what: str) -> str:
    """``/learner/<id>/qtable``."""
    return f"/learner/{learner}/{what}"
