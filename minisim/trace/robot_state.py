"""What the trace writer keeps per robot between records: its channels, its open drive
segment, the records still waiting for their message.

A module of its own because every part of the writer's core reads and updates it: the buffer
and file (:mod:`.core`), the drive points (:mod:`.drive_points`) and the other records'
messages (:mod:`.record_messages`).
"""

from __future__ import annotations

import collections
from typing import Any

from minisim import events as ev
from minisim.trace import schemas as sc
from minisim.trace.overview import Overview


class _Segment:
    """A robot's six clock variables from ``tick`` on, at constant per-tick ``rates``."""

    __slots__ = ("tick", "values", "rates")

    def __init__(self, tick: int, values: tuple[int, ...], rates: tuple[int, ...]) -> None:
        self.tick, self.values, self.rates = tick, values, rates


class _Robot:
    """What the writer keeps per robot: its channels, drive segment, pending records."""

    __slots__ = (
        "name",
        "index",
        "segment",
        "previous",
        "next_sample",
        "perceived",
        "last_perception",
        "music_on",
        "ended",
        "overview",
        "drives",
        "stimuli",
        "motivations",
        "behaviour",
        "learners",
        "step_message",
        "step_learners",
        "acting",
        "log",
        "log_recent",
        "perception",
        "music",
        "recent",
        "last_hour",
    )

    def __init__(self, name: str, index: int, overview: Overview) -> None:
        self.name, self.index = name, index  # its place in _Core._robot_list
        self.segment: _Segment | None = None
        self.previous: tuple[_Segment, int] | None = None
        self.next_sample = 0
        self.perceived = {"user": False, "music": False}
        self.last_perception: dict[str, bytes] = {}  # by sensor: its latest message
        self.music_on: bool | None = None
        self.ended: ev.BehaviourEnded | None = None  # waiting for the start at its instant
        self.overview = overview
        # Channel ids, registered at the run's start.
        self.drives = self.stimuli = self.motivations = self.behaviour = self.learners = 0
        self.step_message: Any = None  # the /learners/step Struct of its learners
        self.step_learners: tuple[str, ...] = ()  # their order in it
        self.acting: int | None = None  # the acting learner's place in a step's updates
        self.log = self.log_recent = self.perception = self.music = 0  # registered when used
        self.last_hour: Any = None  # its /last_hour windows (last_hour.LastHour)
        self.recent: collections.deque[bytes] = collections.deque(
            maxlen=sc.RECENT_LINES
        )  # /log/recent's lines, newest first, as JSON
