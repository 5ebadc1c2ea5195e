"""The trace writer's core: a run's records in, the MCAP file out, in whichever process
writes it (:mod:`.writing_process`, or the run's own where no child process may be started).

Time: ``log_time`` is the scenario's start (read as UTC) plus simulated time, in ns, so the
timeline shows the deployment's real dates; nothing from the wall clock enters the file, and the
same scenario and seed give the same bytes.

The drive points are known only once their segment ends (:mod:`.drive_points`), and the overview
of an hour (:mod:`.overview`) once the path is known past its end, so messages pass through a
reorder buffer and are written in non-decreasing log_time, by :class:`.mcapfile.McapFile`
(messages framed by hand, many at a time), flushed every ``[trace] flush_every`` of simulated
time. The core inherits the rest of its work: the drive points (:mod:`.drive_points`) and the
other records' messages (:mod:`.record_messages`).
"""

from __future__ import annotations

import calendar
import operator
import os
from bisect import bisect_right
from pathlib import Path
from typing import Any

import orjson

from minisim import __version__
from minisim import events as ev
from minisim.model.config import Scenario
from minisim.trace import schemas as sc
from minisim.trace.drive_points import _DrivePoints
from minisim.trace.mcapfile import McapFile
from minisim.trace.record_messages import _RecordMessages
from minisim.trace.robot_state import _Robot

CHUNK_SIZE = 1 << 20
_DRAIN_EVERY = 4096
_TIME = operator.itemgetter(0)


def start_ns(scenario: Scenario) -> int:
    """The scenario's start as ns since the Unix epoch (a naive datetime is read as UTC)."""
    return calendar.timegm(scenario.start.utctimetuple()) * 1_000_000_000


def _ignore(record: ev.Record) -> None:
    pass


def _utf8_name(path: str) -> str:
    """A file's name as the trace holds it, UTF-8 whatever the locale: a name typed under an
    ASCII one keeps its undecodable bytes as surrogates, which no MCAP string can hold."""
    return os.fsencode(Path(path).name).decode("utf-8", "replace")


class _Core(_DrivePoints, _RecordMessages):
    """Turns a run's records into the trace at ``path.part`` (in the writer process, or in
    this one where no child process may be started)."""

    def __init__(self, path: Path, scenario: Scenario, *, seed: int, mode: str) -> None:
        self.part = path.with_name(path.name + ".part")
        self.scenario, self.mode = scenario, mode
        self._t0 = start_ns(scenario)
        self._tick_ms = scenario.model.tick_ms
        self._init_drive_points(scenario)
        self._flush_every = scenario.trace.flush_every_ms
        self._next_flush = self._flush_every

        metadata = {
            # No path: how the file was named on the command line must not change the bytes.
            "scenario": scenario.name,
            "seed": str(seed),
            "mode": mode,
            "minisim_version": __version__,
            "scenario_text": scenario.source_text,
            "start": scenario.start.isoformat(),
            "duration_ms": str(scenario.duration_ms),
        }
        # The scenario file and, for one that extends others, each file it extends (by name):
        # the trace alone holds what is needed to run it again.
        attachments = []
        if scenario.source_text:
            name = _utf8_name(scenario.source_path) or f"{scenario.name}.toml"
            attachments.append((self._t0, name, "application/toml", scenario.source_text.encode()))
        for path, text in scenario.extends_sources:
            attachments.append((self._t0, _utf8_name(path), "application/toml", text.encode()))
        for person in scenario.people:  # the people's calendars too (D-29)
            if person.calendar is not None:
                name = _utf8_name(person.calendar.path) or f"{person.name}.ics"
                text = person.calendar.text.encode()
                attachments.append((self._t0, name, "text/calendar", text))
        self._file = open(self.part, "wb")  # noqa: SIM115 - closed by close()
        try:
            self._mcap = McapFile(
                self._file,
                f"minisim {__version__}",
                chunk_size=CHUNK_SIZE,
                metadata={"minisim": metadata},
                attachments=attachments,
            )
        except BaseException:
            self._file.close()
            raise
        self._channels: dict[str, int] = {}
        self._buffer: list[tuple[int, int, bytes]] = []  # (log ns, channel, data)
        self._drain_at = _DRAIN_EVERY
        self._robots: dict[str, _Robot] = {}
        self._robot_list: list[_Robot] = []  # the same, in order
        self._init_record_messages()
        self.messages = 0
        self._last_ns = self._t0  # the latest message written
        self._closed = False
        self.handlers = {
            ev.RunStarted: self._run_started,
            ev.RunEnded: self._run_ended,
            ev.Drives: self._drives,
            ev.Presence: self._presence,
            ev.Perception: self._perception,
            ev.Music: self._music,
            ev.BehaviourStarted: self._behaviour_started,
            ev.BehaviourEnded: self._behaviour_ended,
            ev.QTable: self._qtable,
            ev.Sample: _ignore,  # the lossless drives already give the wellbeing at every tick
        }

    # ------------------------------------------------------------------ subscriber
    def __call__(self, record: ev.Record) -> None:
        self.handlers[type(record)](record)

    # ------------------------------------------------------------------ writing
    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        """The channel of ``topic``, registered (with its schema) on first use."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channels[topic] = self._mcap.channel(
                topic, schema["title"], orjson.dumps(schema), lane=sc.lane(topic)
            )
        return cid

    def _put(self, t_ms: int, cid: int, message: dict[str, Any]) -> None:
        self._put_encoded(t_ms, cid, orjson.dumps(message))

    def _put_encoded(self, t_ms: int, cid: int, data: bytes) -> None:
        # Buffered in emission order; the sort by time is stable, so messages of one instant
        # keep that order.
        buffer = self._buffer
        buffer.append((self._t0 + t_ms * 1_000_000, cid, data))
        if len(buffer) >= self._drain_at:
            self._drain()

    def _watermark_ms(self) -> int:
        """No message still to come has an earlier time than this: every robot has an open drive
        segment from t = 0 on, its points are not yet written, and its later records come later
        still; an hour's overview comes once the hour is over, stamped inside it. (In twins mode
        the robots' records interleave slice by slice: the slowest rules.)
        """
        mark = None
        tick_ms = self._tick_ms
        for robot in self._robots.values():
            seg = robot.segment
            if seg is None:
                return 0
            t = min(seg.tick * tick_ms, robot.overview.hour_start)
            if mark is None or t < mark:
                mark = t
        return 0 if mark is None else mark

    def _drain(self, everything: bool = False) -> None:
        self._points_of_deferred()
        buffer = self._buffer
        buffer.sort(key=_TIME)
        limit = 0
        if everything:
            cut = len(buffer)
        else:
            limit = self._t0 + self._watermark_ms() * 1_000_000
            cut = bisect_right(buffer, limit, key=_TIME)
        written = buffer[:cut] if cut < len(buffer) else buffer
        if cut:
            self._mcap.messages(written)
        self.messages += cut
        self._last_hours(written, everything, limit)
        if cut < len(buffer):
            del buffer[:cut]
        else:
            self._buffer = []
        # What must wait (an hour's messages before its overview) waits without being sorted
        # again at every message.
        self._drain_at = len(self._buffer) + _DRAIN_EVERY

    def _last_hours(self, written: list, everything: bool, limit_ns: int) -> None:
        """The ``/last_hour`` windows (:mod:`.last_hour`) that the messages just written
        complete: those ending before the watermark, or all of them at the end."""
        windows = self._windows
        if not windows:
            return
        if written:
            self._last_ns = max(self._last_ns, written[-1][0])
        due = []
        for window in windows:
            due += window.finish(self._last_ns) if everything else window.due(limit_ns)
        if due:
            due.sort(key=_TIME)  # the robots' windows of one instant in robot order
            self._mcap.messages(due)
            self.messages += len(due)

    def _maybe_flush(self, t_ms: int) -> None:
        if t_ms < self._next_flush:
            return  # the watermark is never later than the latest record
        mark = self._watermark_ms()
        if mark >= self._next_flush:
            self._drain()
            self._mcap.flush()
            while self._next_flush <= mark:
                self._next_flush += self._flush_every

    # ------------------------------------------------------------------ the end
    def finish(self) -> None:
        """Write what is buffered and finish the file (left at ``.part``)."""
        if self._closed:
            return
        self._closed = True
        try:
            try:
                self._drain(everything=True)
            finally:
                self._mcap.finish()
        finally:
            self._file.close()
