"""The MCAP trace writer: an event subscriber (docs/model.md's run, as Foxglove sees it).

Time: ``log_time`` is the scenario's start (read as UTC) plus simulated time, in ns, so the
timeline shows the deployment's real dates; nothing from the wall clock enters the file, and the
same scenario and seed give the same bytes.

Lossless drives (D-1): the drives and stimuli are piecewise linear on the tick grid, so they are
logged only where a slope changes: where an event changed a rate (unless every step goes on as
before), where a variable reaches a bound and the tick before (the last step onto a bound is
partial), and, for a drive whose ideal lies inside its range, around where its deficit turns.
Linear interpolation between the logged points gives every tick's value. Those points are known
only once the segment ends, and the overview of an hour (:mod:`.overview`) once the path is known
past its end, so messages pass through a reorder buffer and are written in non-decreasing
log_time. Closed segments are kept and their points found many at a time (:mod:`.kinks`, the
same rule as :meth:`_Core._close_segment`, which still serves ``[trace] drives_hz`` and the run's
last segment): the same messages, and in shared mode the same bytes.

Fewer, richer messages: one ``/behaviour`` message per decision (the behaviour that starts and
the one that ended at that instant) and one ``/learners/step`` per decision (every learner's
update), instead of two and three. The frequent messages are msgspec Structs made from their
schemas (:mod:`.messages`), encoded in C. The file is written by :class:`.mcapfile.McapFile`
(messages framed by hand, many at a time), in a process of its own (:class:`TraceWriter`).

Crash safety: the file is written as ``<name>.part``, flushed every ``[trace] flush_every`` of
simulated time, finished in :meth:`TraceWriter.close` (the CLI calls it in ``finally`` and after
SIGINT/SIGTERM stop the run), and renamed to ``<name>`` on success.
"""

from __future__ import annotations

import calendar
import collections
import contextlib
import datetime as dt
import gc
import multiprocessing as mp
import operator
import os
import queue
import signal
import threading
import weakref
from bisect import bisect_right
from collections.abc import Callable
from itertools import chain
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import orjson

from minisim import __version__
from minisim import events as ev
from minisim.events import FAILED, LOST
from minisim.model.config import Scenario
from minisim.model.drives import FIXED, to_fixed
from minisim.model.spaces import BEHAVIOURS, DRIVES, MOTIVATIONS, PAPER_POLICY, STATE_LABELS
from minisim.trace import kinks
from minisim.trace import messages as msg
from minisim.trace import schemas as sc
from minisim.trace.mcapfile import McapFile
from minisim.trace.overview import HOUR, Overview

assert DRIVES == ("tiredness", "boredom", "social", "knowledge")  # spelt out in _put_drives
CHUNK_SIZE = 1 << 20
_DRAIN_EVERY = 4096
_SENSORS = {"user": 0, "music": 1}
_TIME = operator.itemgetter(0)
_PAPER_NAMES = [BEHAVIOURS[b] for b in PAPER_POLICY]
_NO_END = msg.BehaviourEnd(-1, "", -1, "", -1, "", 0.0, 0.0)  # "ended" when none ended
#: Eq. 10's wellbeing, 100 - mean deficit, in fixed point times 4: computed from the exact
#: integers, each wellbeing is the float nearest its exact value (10.2, not 10.200000000000003,
#: which is what a viewer's legend would print).
_WELL_FP = 400 * FIXED
_ZEROS = (0,) * 12  # a first segment's "previous" values and rates
_DEFER = 2048  # closed segments whose points are found together, at most
#: Zero-padded numbers for the log's clock, looked up: format specs cost five times as much.
_TWO = [f"{i:02d}" for i in range(100)]
_THREE = [f"{i:03d}" for i in range(1000)]


def start_ns(scenario: Scenario) -> int:
    """The scenario's start as ns since the Unix epoch (a naive datetime is read as UTC)."""
    return calendar.timegm(scenario.start.utctimetuple()) * 1_000_000_000


def qtable_message(q: tuple[tuple[float, ...], ...]) -> bytes:
    """A Q table's ``/learner/<id>/qtable`` message (JSON): the greedy and the paper's action
    first, and values to 3 decimals (one numpy call per table), a table read at a glance (the
    exact values are in /learners/step). The greedy action is numpy's argmax of the exact
    values: the first of the largest."""
    a = np.fromiter(chain.from_iterable(q), dtype=float, count=len(q) * len(q[0]))
    a = a.reshape(len(q), -1)
    rows = map(
        msg.QTableRow,
        STATE_LABELS,
        [BEHAVIOURS[g] for g in a.argmax(axis=1).tolist()],
        _PAPER_NAMES,
        *a.round(3).T.tolist(),
    )
    return msg.encode(msg.QTable(list(rows)))


def _ignore(record: ev.Record) -> None:
    pass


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
        self.recent: collections.deque[bytes] = collections.deque(
            maxlen=sc.RECENT_LINES
        )  # /log/recent's lines, newest first, as JSON


class _Core:
    """Turns a run's records into the trace at ``path.part`` (in the writer process, or in
    this one where no child process may be started)."""

    def __init__(self, path: Path, scenario: Scenario, *, seed: int, mode: str) -> None:
        self.part = path.with_name(path.name + ".part")
        self.scenario, self.mode = scenario, mode
        self._t0 = start_ns(scenario)
        model = scenario.model
        self._tick_ms = model.tick_ms
        bounded = (*model.drives, *model.stimuli)  # the clock's six variables, in its order
        self._lo = [to_fixed(x.low) for x in bounded]
        self._hi = [to_fixed(x.high) for x in bounded]
        self._ideal = [to_fixed(d.ideal) for d in model.drives]
        self._lo_a, self._hi_a = np.array(self._lo), np.array(self._hi)
        self._ideal_a = np.array(self._ideal)
        self._deferred: list[int] = []  # closed segments, kinks.ROW integers each, flat
        self._deferred_owners: list[int] = []  # each deferred segment's robot (its index)
        hz = scenario.trace.drives_hz
        self._sample_ms = round(1000 / hz) if hz > 0 else 0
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
            name = Path(scenario.source_path).name or f"{scenario.name}.toml"
            attachments.append((self._t0, name, "application/toml", scenario.source_text.encode()))
        for path, text in scenario.extends_sources:
            attachments.append((self._t0, Path(path).name, "application/toml", text.encode()))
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
        self._first_robot = ""
        self._learners: tuple[str, ...] = ()
        self._with_robot: dict[str, bool] = {}  # person: truly with the robot
        self._qtables: dict[str, int] = {}  # learner: its Q-table channel
        self._dates: dict[int, str] = {}  # day since the epoch: its date, as the log shows it
        self.messages = 0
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
                topic, schema["title"], orjson.dumps(schema)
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

    def _log(self, t_ms: int, robot: str, level: int, text: str) -> None:
        ns = self._t0 + t_ms * 1_000_000
        sec = ns // 1_000_000_000
        message = {
            "timestamp": {"sec": sec, "nsec": ns % 1_000_000_000},
            "level": level,
            "message": text,
            "name": robot,
            "file": "",
            "line": 0,
        }
        r = self._robots[robot]
        if not r.log:
            r.log = self._channel(self._topic(robot, sc.LOG_TOPIC), sc.LOG_SCHEMA)
            r.log_recent = self._channel(
                self._topic(robot, sc.LOG_RECENT_TOPIC), sc.LOG_RECENT_SCHEMA
            )
        self._put(t_ms, r.log, message)
        # /log/recent: each line encoded once, the message joined from the lines' bytes (what
        # orjson.dumps of {"lines": [...]} gives, a line at a time).
        day, rest = divmod(sec, 86_400)
        date = self._dates.get(day)
        if date is None:
            date = self._dates[day] = f"{dt.datetime.fromtimestamp(day * 86_400, dt.UTC):%Y-%m-%d}"
        hours, rest = divmod(rest, 3600)
        clock = f"{_TWO[hours]}:{_TWO[rest // 60]}:{_TWO[rest % 60]}.{_THREE[t_ms % 1000]}"
        recent = r.recent
        recent.appendleft(
            orjson.dumps(
                {
                    "time": f"{date} {clock}",
                    "level": sc.LOG_LEVELS[level],
                    "message": text,
                }
            )
        )
        self._put_encoded(t_ms, r.log_recent, b'{"lines":[' + b",".join(recent) + b"]}")

    def _topic(self, robot: str, topic: str) -> str:
        return sc.robot_topic(self.mode, robot, topic)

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
        if everything:
            cut = len(buffer)
        else:
            limit = self._t0 + self._watermark_ms() * 1_000_000
            cut = bisect_right(buffer, limit, key=_TIME)
        if cut:
            self._mcap.messages(buffer[:cut] if cut < len(buffer) else buffer)
        self.messages += cut
        if cut < len(buffer):
            del buffer[:cut]
        else:
            self._buffer = []
        # What must wait (an hour's messages before its overview) waits without being sorted
        # again at every message.
        self._drain_at = len(self._buffer) + _DRAIN_EVERY

    def _maybe_flush(self, t_ms: int) -> None:
        if t_ms < self._next_flush:
            return  # the watermark is never later than the latest record
        mark = self._watermark_ms()
        if mark >= self._next_flush:
            self._drain()
            self._mcap.flush()
            while self._next_flush <= mark:
                self._next_flush += self._flush_every

    # ------------------------------------------------------------------ drives (lossless)
    def _drives(self, r: ev.Drives) -> None:
        tick = r.t_ms // self._tick_ms
        robot = self._robots[r.robot]
        seg = robot.segment
        if seg is not None and seg.tick == tick:
            seg.rates = r.rates_fp  # same tick, same values: only the slope from here changes
            return
        if seg is not None:
            known = tick * self._tick_ms
            if self._sample_ms:
                self._close_segment(robot, seg, tick)
            else:
                self._defer_segment(robot, seg, tick)
            overview = robot.overview
            overview.known_until(known, r.values_fp)
            if overview.hour_start + HOUR <= known:  # an hour ends: it needs its points
                self._points_of_deferred()
                self._overview(robot, overview.complete(known))
        robot.segment = _Segment(tick, r.values_fp, r.rates_fp)
        self._maybe_flush(r.t_ms)

    def _defer_segment(self, robot: _Robot, seg: _Segment, until: int) -> None:
        """Keep the closed segment ``seg`` for :meth:`_points_of_deferred`, which finds the
        points of many segments at once (:mod:`.kinks`). Until then its messages are not in
        the buffer; every reader of the buffer (a drain, an hour's overview) first calls it,
        and the buffer is sorted by time before it is written, so the file holds the messages
        of the segment-by-segment rule (:meth:`_close_segment`): in shared mode the same
        bytes; in twins mode two robots' messages at one instant may come in another order."""
        span = until - seg.tick
        prev = robot.previous
        robot.previous = (seg, span)
        if prev is None:
            row = (seg.tick, span, 0, 0, *seg.values, *seg.rates, *_ZEROS)
        else:
            p, pspan = prev
            row = (seg.tick, span, 1, pspan, *seg.values, *seg.rates, *p.values, *p.rates)
        self._deferred += row
        self._deferred_owners.append(robot.index)
        if len(self._deferred_owners) >= _DEFER:
            self._points_of_deferred()

    def _points_of_deferred(self) -> None:
        """Buffer the lossless points of the deferred segments, in their order."""
        if not self._deferred:
            return
        flat = self._deferred
        rows = np.fromiter(flat, dtype=np.int64, count=len(flat)).reshape(-1, kinks.ROW)
        owners = self._deferred_owners
        self._deferred, self._deferred_owners = [], []
        seg, group, tick = kinks.segment_points(rows, self._lo_a, self._hi_a, self._ideal_a)
        k = tick - rows[seg, kinks.START]
        v = rows[seg, kinks.VALUES]
        r = rows[seg, kinks.RATES]
        x = np.clip(v + k[:, None] * r, self._lo_a, self._hi_a)
        t_ms = tick * self._tick_ms
        ns = self._t0 + t_ms * 1_000_000
        owner = np.fromiter(owners, dtype=np.int64, count=len(owners))[seg]
        # Drive points, then stimuli points, each in (segment, tick) order: the buffer's stable
        # sort by time gives a robot's drive point before its stimuli point at an instant.
        # The messages are built and encoded a batch at a time (messages.json_lines).
        d = np.flatnonzero(group == 0)
        owner_d = owner[d]
        xd = x[d, :4]
        deficits_fp = np.abs(xd - self._ideal_a)
        drives = xd / FIXED
        wellbeing = (_WELL_FP - deficits_fp.sum(axis=1)) / (4 * FIXED)
        columns = (*drives.T.tolist(), *(deficits_fp / FIXED).T.tolist(), wellbeing.tolist())
        data = msg.json_lines(list(map(msg.DrivePoint, *columns)))
        cids = np.array([rb.drives for rb in self._robot_list])[owner_d]
        self._buffer += zip(ns[d].tolist(), cids.tolist(), data, strict=True)
        block = np.column_stack((t_ms[d], drives, wellbeing))
        if len(self._robot_list) == 1:
            self._robot_list[0].overview.add_points(block)
        else:
            for robot in self._robot_list:
                mine = owner_d == robot.index
                if mine.any():
                    robot.overview.add_points(block[mine])
        st = np.flatnonzero(group == 1)
        user, music = (x[st, 4:] / FIXED).T.tolist()
        data = msg.json_lines(list(map(msg.StimuliPoint, user, music)))
        cids = np.array([rb.stimuli for rb in self._robot_list])[owner[st]]
        self._buffer += zip(ns[st].tolist(), cids.tolist(), data, strict=True)

    def _close_segment(self, robot: _Robot, seg: _Segment, until: int, last: bool = False) -> None:
        """Log the points of ``seg`` in ticks [seg.tick, until) (and at ``until - 1`` if ``last``:
        the run's final tick ends every path)."""
        v, r, lo, hi, ideals = seg.values, seg.rates, self._lo, self._hi, self._ideal
        start, span = seg.tick, until - seg.tick
        drive_ticks: set[int] = set()
        stim_ticks: set[int] = set()
        prev = robot.previous
        robot.previous = (seg, span)
        # drives.advance and ticks_to_bound, inlined: this runs at every change of slope.
        for i in range(6):
            x0, ri, lo_i, hi_i = v[i], r[i], lo[i], hi[i]
            if prev is not None and (x0 == lo_i and ri <= 0 or x0 == hi_i and ri >= 0):
                # Held at a bound for the whole segment (most stimuli, most of the time): no
                # bound to reach, no ideal to cross; a kink at the start only if it moved into
                # the bound (or its deficit turned there) on the previous segment's last step.
                p, pspan = prev
                x = p.values[i] + (pspan - 1) * p.rates[i]
                if x != x0 and (lo_i if x < lo_i else hi_i if x > hi_i else x) != x0:
                    (drive_ticks if i < 4 else stim_ticks).add(start)
                continue
            ticks = drive_ticks if i < 4 else stim_ticks
            x = x0 + ri
            after = lo_i if x < lo_i else hi_i if x > hi_i else x
            # The first tick is a kink if the variable's (or its deficit's) step into it, at the
            # end of the previous segment, differs from its step out of it: a variable held at a
            # bound steps by 0 even with an unchanged rate, and a deficit turns at the ideal.
            if prev is None:
                ticks.add(start)
            else:
                p, pspan = prev
                x = p.values[i] + (pspan - 1) * p.rates[i]
                before = lo_i if x < lo_i else hi_i if x > hi_i else x
                if x0 - before != after - x0:
                    ticks.add(start)
                elif i < 4:
                    ideal = ideals[i]
                    if abs(x0 - ideal) - abs(before - ideal) != abs(after - ideal) - abs(
                        x0 - ideal
                    ):
                        ticks.add(start)
            # Reaching a bound: the last step onto it is usually partial, so the slope changes
            # at the tick before and at the bound (a bound at ``until``, the next segment's first
            # tick, is that segment's to decide).
            if ri > 0 and x0 < hi_i:
                k = -((x0 - hi_i) // ri)
            elif ri < 0 and x0 > lo_i:
                k = -((lo_i - x0) // -ri)
            else:
                k = span + 1
            if k <= span:
                ticks.add(start + k - 1)
                if k < span:
                    ticks.add(start + k)
            if i < 4 and ri and lo_i < ideals[i] < hi_i:
                # The deficit |x - ideal| turns where x crosses the ideal: log both ticks around.
                k = (ideals[i] - x0) / ri
                if 0 < k < span:
                    ticks.update((start + int(k), start + min(span - 1, int(k) + 1)))
        if last:
            drive_ticks.add(until - 1)
            stim_ticks.add(until - 1)
        tick_ms = self._tick_ms
        for tick in sorted(drive_ticks):
            self._put_drives(robot, tick * tick_ms, seg, tick - start, True)
        for tick in sorted(stim_ticks):
            self._put_stimuli(robot, tick * tick_ms, seg, tick - start)
        if self._sample_ms:
            self._samples(robot, seg, until)

    def _samples(self, robot: _Robot, seg: _Segment, until: int) -> None:
        # [trace] drives_hz: regular samples; a sample between ticks holds the last tick's value.
        t = robot.next_sample
        end = until * self._tick_ms
        while t < end:
            if t >= seg.tick * self._tick_ms:
                k = t // self._tick_ms - seg.tick
                self._put_drives(robot, t, seg, k, False)
                self._put_stimuli(robot, t, seg, k)
            t += self._sample_ms
        robot.next_sample = t

    def _put_drives(self, robot: _Robot, t_ms: int, seg: _Segment, k: int, kink: bool) -> None:
        # drives.advance inlined (this and _put_stimuli make most of the messages).
        v, r, lo, hi, ideal = seg.values, seg.rates, self._lo, self._hi, self._ideal
        x = []
        for i in (0, 1, 2, 3):
            xi = v[i] + k * r[i]
            x.append(lo[i] if xi < lo[i] else hi[i] if xi > hi[i] else xi)
        x0, x1, x2, x3 = x
        d0, d1 = abs(x0 - ideal[0]), abs(x1 - ideal[1])
        d2, d3 = abs(x2 - ideal[2]), abs(x3 - ideal[3])
        wellbeing = (_WELL_FP - (d0 + d1 + d2 + d3)) / (4 * FIXED)
        d0, d1, d2, d3 = d0 / FIXED, d1 / FIXED, d2 / FIXED, d3 / FIXED
        message = msg.DrivePoint(
            x0 / FIXED, x1 / FIXED, x2 / FIXED, x3 / FIXED, d0, d1, d2, d3, wellbeing
        )
        buffer = self._buffer
        buffer.append((self._t0 + t_ms * 1_000_000, robot.drives, msg.encode(message)))
        if kink:  # a breakpoint of the path (regular samples lie on it and add nothing)
            robot.overview.point(t_ms, x, wellbeing)
        if len(buffer) >= self._drain_at:
            self._drain()

    def _put_stimuli(self, robot: _Robot, t_ms: int, seg: _Segment, k: int) -> None:
        v, r, lo, hi = seg.values, seg.rates, self._lo, self._hi
        user = v[4] + k * r[4]
        music = v[5] + k * r[5]
        message = msg.StimuliPoint(
            (lo[4] if user < lo[4] else hi[4] if user > hi[4] else user) / FIXED,
            (lo[5] if music < lo[5] else hi[5] if music > hi[5] else music) / FIXED,
        )
        buffer = self._buffer
        buffer.append((self._t0 + t_ms * 1_000_000, robot.stimuli, msg.encode(message)))
        if len(buffer) >= self._drain_at:
            self._drain()

    # ------------------------------------------------------------------ overview
    def _overview(self, robot: _Robot, periods: list) -> None:
        """Buffer the finished periods' messages. Not drained in between: the hour's start no
        longer holds the watermark back, and its later minutes are still to be buffered."""
        if not periods:
            return
        topic, channel, t0 = self._topic, self._channel, self._t0
        schema = sc.overview_schema(robot.overview.people)
        channels = {
            kind: (
                channel(topic(robot.name, sc.OVERVIEW_TOPICS[kind]), schema),
                channel(
                    topic(robot.name, sc.LEARNERS_OVERVIEW_TOPICS[kind]),
                    sc.LEARNERS_OVERVIEW_SCHEMA,
                )
                if robot.overview.learner is not None
                else 0,
            )
            for kind in ("minute", "hour")
        }
        buffer = self._buffer
        for t_ms, kind, message, learner in periods:
            cid, learner_cid = channels[kind]
            ns = t0 + t_ms * 1_000_000
            buffer.append((ns, cid, message))
            if learner is not None:
                buffer.append((ns, learner_cid, learner))

    # ------------------------------------------------------------------ other records
    def _run_started(self, r: ev.RunStarted) -> None:
        self._first_robot = r.robots[0]
        self._learners = r.learners
        people = [p.name for p in self.scenario.people]
        acting = self.scenario.learning.acting
        topic, channel = self._topic, self._channel
        for name in r.robots:
            if self.mode == "twins":
                mine = [name] if name in r.learners else []
                learner = name if mine else None
            else:
                mine = list(r.learners)
                learner = acting if acting in mine else (mine[0] if mine else None)
            overview = Overview(people, self._ideal, learner)
            robot = self._robots[name] = _Robot(name, len(self._robot_list), overview)
            self._robot_list.append(robot)
            robot.drives = channel(topic(name, sc.DRIVES_TOPIC), sc.DRIVES_SCHEMA)
            robot.stimuli = channel(topic(name, sc.STIMULI_TOPIC), sc.STIMULI_SCHEMA)
            robot.motivations = channel(topic(name, sc.MOTIVATIONS_TOPIC), sc.MOTIVATIONS_SCHEMA)
            robot.behaviour = channel(topic(name, sc.BEHAVIOUR_TOPIC), sc.BEHAVIOUR_SCHEMA)
            if mine:
                schema = sc.learners_step_schema(mine)
                robot.learners = channel(topic(name, sc.LEARNERS_STEP_TOPIC), schema)
                robot.step_message = msg.struct_of(schema)
                robot.step_learners = tuple(mine)
            self._log(
                0,
                name,
                sc.INFO,
                f"run of {r.scenario} started: seed {r.seed}, "
                f"{r.mode} mode, learners {', '.join(r.learners)}",
            )

    def _run_ended(self, r: ev.RunEnded) -> None:
        end_tick = r.t_ms // self._tick_ms
        for robot in self._robots.values():
            if robot.ended is not None:
                self._write_behaviour(robot, robot.ended.t_ms, None, robot.ended)
            if robot.segment is not None:
                self._points_of_deferred()  # the last segment's rule needs the one before
                self._close_segment(robot, robot.segment, end_tick + 1, last=True)
            self._overview(robot, robot.overview.finish(r.t_ms))
            self._close_states(robot, r.t_ms)
            how = "interrupted" if r.interrupted else "ended"
            self._log(r.t_ms, robot.name, sc.WARNING if r.interrupted else sc.INFO, f"run {how}")
        for robot in self._robots.values():
            robot.segment = None

    def _close_states(self, robot: _Robot, t_ms: int) -> None:
        """Repeat, at the run's end, the latest presence, perception and music message: a
        viewer draws a state until its next message, so the last state would otherwise stop
        at its change instead of reaching the end of the run."""
        if robot.name == self._first_robot:
            cid = self._channel(sc.PRESENCE_TOPIC, sc.PRESENCE_SCHEMA)
            for person in self._with_robot:
                self._put(t_ms, cid, self._presence_message(person))
        if robot.last_perception:
            cid = self._channel(self._topic(robot.name, sc.PERCEPTION_TOPIC), sc.PERCEPTION_SCHEMA)
            for sensor in sorted(robot.last_perception):
                self._put_encoded(t_ms, cid, robot.last_perception[sensor])
        if robot.music_on is not None:
            cid = self._channel(self._topic(robot.name, sc.MUSIC_TOPIC), sc.MUSIC_SCHEMA)
            self._put(t_ms, cid, {"on": robot.music_on})

    def _presence_message(self, person: str) -> dict[str, Any]:
        with_robot = [p for p, there in self._with_robot.items() if there]
        return {
            "person": person,
            "present": self._with_robot[person],
            "count": len(with_robot),
            "someone_with_robot": bool(with_robot),
            "people_with_robot": ", ".join(with_robot),
        }

    def _presence(self, r: ev.Presence) -> None:
        self._robots[r.robot].overview.presence(r.t_ms, r.person, r.present, r.count)
        # The people are the same in every twin's household: log them once.
        if r.robot != self._first_robot:
            return
        self._with_robot[r.person] = r.present
        message = self._presence_message(r.person)
        message["count"] = r.count
        message["someone_with_robot"] = r.count > 0
        self._put(r.t_ms, self._channel(sc.PRESENCE_TOPIC, sc.PRESENCE_SCHEMA), message)
        verb = "arrives" if r.present else "leaves"
        self._log(r.t_ms, r.robot, sc.INFO, f"{r.person} {verb} ({r.count} with the robot)")

    def _perception(self, r: ev.Perception) -> None:
        robot = self._robots[r.robot]
        now = robot.perceived
        now[r.sensor] = r.perceived
        robot.overview.perceived(r.t_ms, _SENSORS[r.sensor], r.perceived)
        message = msg.encode(
            msg.Perception(r.sensor, r.perceived, r.truth, r.error, now["user"], now["music"])
        )
        robot.last_perception[r.sensor] = message
        if not robot.perception:
            topic = self._topic(r.robot, sc.PERCEPTION_TOPIC)
            robot.perception = self._channel(topic, sc.PERCEPTION_SCHEMA)
        self._put_encoded(r.t_ms, robot.perception, message)

    def _music(self, r: ev.Music) -> None:
        robot = self._robots[r.robot]
        robot.overview.music(r.t_ms, r.on)
        robot.music_on = r.on
        if not robot.music:
            robot.music = self._channel(self._topic(r.robot, sc.MUSIC_TOPIC), sc.MUSIC_SCHEMA)
        self._put(r.t_ms, robot.music, {"on": r.on})
        self._log(r.t_ms, r.robot, sc.INFO, f"music player {'on' if r.on else 'off'}")

    def _motivations(self, robot: _Robot, r: ev.BehaviourEnded) -> None:
        """The ``/motivations`` message of the decision after ``r``."""
        # To 9 decimals: what the float arithmetic of Eq. 7 adds beyond that is noise
        # (0.09999999999999432), which a viewer's legend prints in full (msg.nine_decimals).
        nine = msg.nine_decimals
        m0, m1, m2, m3 = r.motivations
        dominant = r.dominant
        message = msg.Motivations(
            nine(m0),
            nine(m1),
            nine(m2),
            nine(m3),
            dominant,
            MOTIVATIONS[dominant],
            r.next_state,
            STATE_LABELS[r.next_state],
            nine(r.wellbeing),
        )
        self._put_encoded(r.t_ms, robot.motivations, msg.encode(message))

    def _behaviour_started(self, r: ev.BehaviourStarted) -> None:
        robot = self._robots[r.robot]
        robot.overview.behaviour.set(r.t_ms, r.behaviour)
        ended = robot.ended
        if ended is not None and ended.t_ms != r.t_ms:  # not at this instant: on its own
            self._write_behaviour(robot, ended.t_ms, None, ended)
            ended = None
        robot.ended = None
        self._write_behaviour(robot, r.t_ms, r, ended)

    def _write_behaviour(
        self,
        robot: _Robot,
        t_ms: int,
        started: ev.BehaviourStarted | None,
        ended: ev.BehaviourEnded | None,
    ) -> None:
        """One ``/behaviour`` message: ``started`` runs from ``t_ms`` on, ``ended`` ended
        there; with no start (a run that stopped right after an end) the ended one is repeated
        at the top with ``running`` false."""
        if ended is None:
            end = _NO_END
        else:
            end = msg.BehaviourEnd(
                ended.behaviour,
                BEHAVIOURS[ended.behaviour],
                ended.state,
                STATE_LABELS[ended.state],
                ended.next_state,
                ended.outcome,
                ended.duration_ms / 1000,
                ended.reward,
            )
        if started is not None:
            b, state, feasible = started.behaviour, started.state, started.feasible
        else:
            b, state, feasible = ended.behaviour, ended.state, ended.outcome != FAILED
        message = msg.Behaviour(
            b,
            BEHAVIOURS[b],
            max(state, 0),
            STATE_LABELS[state] if state >= 0 else "",
            feasible,
            started is not None,
            end,
        )
        self._put_encoded(t_ms, robot.behaviour, msg.encode(message))

    def _behaviour_ended(self, r: ev.BehaviourEnded) -> None:
        """A step: the learners' updates, the end (written with the next start, at this
        instant), the next decision's motivations, in the order of their messages."""
        robot = self._robots[r.robot]
        if r.updates:  # an outside agent (minisim.faces.gym) has no built-in learner to report
            self._learners_step(robot, r)
        if robot.ended is not None:  # two ends without a start between: the first on its own
            self._write_behaviour(robot, robot.ended.t_ms, None, robot.ended)
        robot.ended = r
        overview = robot.overview
        overview.behaviour.set(r.t_ms, len(BEHAVIOURS))  # idle until the next start
        overview.ended(r.t_ms, r.outcome, r.reward)
        if r.outcome in (FAILED, LOST):
            why = "its needs were missing at the start" if r.outcome == FAILED else "lost its needs"
            self._log(r.t_ms, r.robot, sc.INFO, f"{BEHAVIOURS[r.behaviour]} {r.outcome}: {why}")
        self._motivations(robot, r)

    def _learners_step(self, robot: _Robot, r: ev.BehaviourEnded) -> None:
        """The step's ``/learners/step`` message: every learner's update in one."""
        Update = msg.Update
        updates = [
            Update(q_before, q_after, alpha, 0.0 if temperature is None else temperature, planning)
            for _, q_before, q_after, alpha, temperature, planning in r.updates
        ]
        acting = robot.acting
        if acting is None:  # the first step
            acting = self._step_order(robot, r)
        if acting >= 0:
            robot.overview.step(r.t_ms, updates[acting].temperature, r.reward)
        message = robot.step_message(
            r.state,
            STATE_LABELS[r.state],
            r.behaviour,
            BEHAVIOURS[r.behaviour],
            r.reward,
            r.next_state,
            *updates,
        )
        self._put_encoded(r.t_ms, robot.learners, msg.encode(message))

    @staticmethod
    def _step_order(robot: _Robot, r: ev.BehaviourEnded) -> int:
        """The acting learner's place in a robot's updates (-1: none of them), checked to be
        the message's order at the robot's first step: it is the order of its learners, fixed
        for the run (:class:`ev.BehaviourEnded`)."""
        names = tuple(u[0] for u in r.updates)
        if names != robot.step_learners:
            raise ValueError(f"updates of {names} where {robot.step_learners} were expected")
        learner = robot.overview.learner
        robot.acting = names.index(learner) if learner in names else -1
        return robot.acting

    def _qtable(self, r: ev.QTable) -> None:
        cid = self._qtables.get(r.learner)
        if cid is None:
            topic = sc.learner_topic(r.learner, "qtable")
            cid = self._qtables[r.learner] = self._channel(topic, sc.QTABLE_SCHEMA)
        self._put_encoded(r.t_ms, cid, qtable_message(r.q))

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


def _writer_main(
    conn: Connection,
    inherited: Connection | None,
    path: Path,
    scenario: Scenario,
    seed: int,
    mode: str,
) -> None:
    """The writing process: rebuilds the parent's records and writes the trace.

    It ignores SIGINT/SIGTERM (the parent decides when the run ends) and, if the parent dies
    (the pipe closes), finishes the file it has, left as ``.part`` for ``minisim recover``.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if inherited is not None:
        # A forked child holds a copy of the parent's end of the pipe: closed, so that the
        # parent's death reaches recv_bytes() as EOF instead of leaving this process waiting.
        inherited.close()
        # The parent's objects, inherited, are never garbage here: out of the collector's way
        # (its passes would walk them all, and touching them copies their pages).
        gc.freeze()
    # Each message makes short-lived dicts and tuples, freed by reference counting; none of
    # them form cycles, so the collector's passes (every 700 allocations) find nothing: rare
    # ones instead (3% of the process's instructions, measured with callgrind).
    gc.set_threshold(50_000, 50, 100)
    try:
        core = _Core(path, scenario, seed=seed, mode=mode)
    except OSError as exc:
        _report(conn, exc)
        return
    decode = msgspec.msgpack.Decoder(list[ev.Record]).decode
    handlers = core.handlers
    finished = False
    batches = _read_ahead(conn)
    try:
        while data := batches():
            for record in decode(data):
                handlers[type(record)](record)
        finished = True
    except EOFError:
        pass
    except OSError as exc:  # a full disk, an I/O error: the parent says it, in one line
        with contextlib.suppress(OSError):
            core.finish()  # what can still be written stays in the .part
        _report(conn, exc)
        return
    try:
        core.finish()
    except OSError as exc:
        _report(conn, exc)
        return
    if finished:
        conn.send(core.messages)


#: Batches the writing process reads ahead of the one it is writing (each a slice of the run,
#: at most an hour: ~100 kB). What it has read but not written is lost if the machine crashes.
_READ_AHEAD = 4


def _read_ahead(conn: Connection) -> Callable[[], bytes]:
    """The batches from ``conn`` (``b""`` ends them; ``EOFError``/``OSError`` as read), read by
    a thread up to :data:`_READ_AHEAD` ahead. Both processes' work per batch varies: reading
    one at a time, each waited for the other now and then, and a traced run took 58 ms longer
    than its busier process's CPU time (median of 20 five-day runs); reading 16 ahead, 32 ms
    (4 and 16 did not differ: 47 and 41 ms over 15 runs each, later). Reading blocks outside
    the GIL, so the thread takes little from the writing."""
    ready: queue.Queue[bytes | BaseException] = queue.Queue(maxsize=_READ_AHEAD)

    def read() -> None:
        while True:
            try:
                data = conn.recv_bytes()
            except (EOFError, OSError) as exc:
                ready.put(exc)
                return
            ready.put(data)
            if not data:
                return

    threading.Thread(target=read, name="minisim-trace-reader", daemon=True).start()

    def get() -> bytes:
        item = ready.get()
        if isinstance(item, BaseException):
            raise item
        return item

    return get


def _report(conn: Connection, exc: OSError) -> None:
    """Tell the parent why the trace cannot be written (it raises it from ``close()``)."""
    cause = exc
    while cause.__cause__ is not None and isinstance(cause.__cause__, OSError):
        cause = cause.__cause__
    text = cause.strerror or str(cause)
    with contextlib.suppress(OSError, EOFError):
        name = getattr(cause, "filename", None)
        conn.send(("error", f"{name}: {text}" if name else text))


#: Records forwarded per batch to the writing process (at most: also at every flush time).
_BATCH = 2048


class TraceWriter:
    """Writes every record of a run to ``path`` (via ``path.part``). Use as a subscriber.

    Profiled, writing the trace cost about twice the simulation in Python (the lossless drive
    points, the overview, JSON, MCAP framing): here it runs in a second process. The bus
    appends each record to this subscriber's buffer (its ``sink``); at the end of each slice
    of the run (``slice_ended``, at least every flush period: ``slice_ms``) the batch is
    forwarded, encoded by msgspec (MessagePack, in C: a sixth of what pickling it cost).
    Everything else, the Q tables' messages included, is built in the writing process: on an
    idle machine this process, the run's, is the slower of the two (docs/trace-speed.md). Called
    directly, it takes one record (and forwards a batch that passes a flush time). The process
    decodes the same records and runs the same code (:class:`_Core`) on the same sequence, so
    the bytes do not depend on the batching. A daemon process (a worker of a process pool, of
    Gymnasium's AsyncVectorEnv) may not start children: there the records go to
    :class:`_Core` in this process, to the same bytes.
    """

    #: The lossless drives already give the wellbeing at every tick (:meth:`ev.Bus.wants`).
    ignores = frozenset({ev.Sample})

    def __new__(cls, *args: Any, **kwargs: Any) -> TraceWriter:
        if cls is TraceWriter and mp.current_process().daemon:
            cls = _InProcessTraceWriter
        return super().__new__(cls)

    def __init__(self, path: Path | str, scenario: Scenario, *, seed: int, mode: str) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.messages = 0
        self._closed = False
        self._core: _Core | None = None
        self._start(scenario, seed, mode)

    def _start(self, scenario: Scenario, seed: int, mode: str) -> None:
        """Start the writing process."""
        self._flush_every = self.slice_ms = scenario.trace.flush_every_ms
        self._next_send = self._flush_every
        self._buffer: list[ev.Record] = []
        # The bus hands the records straight to the buffer (:class:`ev.Bus`), in C: calling
        # this object for each was a sixth of what the trace added to the simulation's
        # process (callgrind). They go at slice ends, which come at least every flush period.
        self.sink = self._buffer.append
        self._encode = msgspec.msgpack.Encoder(enc_hook=_plain).encode
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        self._conn, child = ctx.Pipe()
        inherited = self._conn if ctx.get_start_method() == "fork" else None
        self._process = ctx.Process(
            target=_writer_main,
            args=(child, inherited, self.path, scenario, seed, mode),
            name="minisim-trace-writer",
            daemon=True,
        )
        self._process.start()
        child.close()
        # Batches are sent from the run's own thread: when the process is behind, the run waits
        # in write() (the process is then the slower of the two anyway). A sending thread, as
        # before, had to win the GIL back from the busy simulation after every write (up to the
        # 5 ms switch interval each); now and then it fell behind and left the process waiting
        # for data (3 of 7 runs at 2.1-2.5x the untraced run, against at most 2.0x without it).
        self._send_error: BaseException | None = None
        # A writer never closed (the program ends without close()): at exit the pipe closes,
        # so the process sees EOF and ends too, its file left as ``.part`` (it ignores SIGTERM,
        # and multiprocessing's exit handler would otherwise wait for it forever).
        self._abandon = weakref.finalize(self, self._conn.close)

    def __call__(self, record: ev.Record) -> None:
        """Take one record (a caller that is no :class:`ev.Bus`: the bus uses :attr:`sink`)."""
        self._buffer.append(record)
        self.slice_ended(record.t_ms)

    def slice_ended(self, t_ms: int) -> None:
        """The records up to ``t_ms`` are in: forward them once they pass the next flush time
        (or fill a batch)."""
        if t_ms >= self._next_send or len(self._buffer) >= _BATCH:
            self._send(t_ms)

    def _send(self, t_ms: int) -> None:
        """Forward the batch; the next one goes at the latest when the records pass the next
        flush time, so the process can flush what a crash must not lose."""
        batch = self._buffer
        if batch:
            data = self._encode(batch)
            batch.clear()  # the same list: the bus appends to it
            if self._send_error is None:  # after a failed send the records are dropped
                try:
                    self._conn.send_bytes(data)
                except OSError as exc:  # the process is gone: close() says why
                    self._send_error = exc
                except BaseException as exc:
                    # Interrupted mid-batch (a KeyboardInterrupt): what follows could not be
                    # read; the process finishes its file at the end of the stream.
                    self._send_error = exc
                    self._conn.close()
                    raise
        every = self._flush_every
        self._next_send = (t_ms // every + 1) * every

    def close(self, success: bool = True) -> Path:
        """Write what is buffered, finish the file and, on success, rename it from ``.part``.

        Returns the path of the file left on disk.
        """
        if self._closed:
            return self.path if success else self.part
        self._closed = True
        if self._core is not None:
            self._core.finish()
            self.messages = self._core.messages
        else:
            self._send(0)
            if self._send_error is None:
                with contextlib.suppress(OSError):  # gone: the exit code says how
                    self._conn.send_bytes(b"")  # the end of the records
            reply: object = None
            with contextlib.suppress(OSError, EOFError):  # gone: the exit code says how
                reply = self._conn.recv()
            self._abandon.detach()
            self._conn.close()
            self._process.join()
            if isinstance(reply, tuple) and reply[:1] == ("error",):
                raise OSError(f"cannot write the trace {self.part}: {reply[1]}")
            if isinstance(reply, int):
                self.messages = reply
            if self._process.exitcode != 0:
                raise OSError(
                    f"the trace writer process failed (exit code {self._process.exitcode})"
                )
        if success:
            os.replace(self.part, self.path)
            return self.path
        return self.part

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(success=exc_type is None)


def _plain(value: object) -> object:
    """A numpy scalar that reached a record (an outside agent's action, say) as its Python
    number: what the trace's encoder can write."""
    if isinstance(value, np.generic):
        return value.item()
    raise NotImplementedError(f"a record holds a {type(value).__name__}, which cannot be traced")


class _InProcessTraceWriter(TraceWriter):
    """A :class:`TraceWriter` in a daemon process: the records go to :class:`_Core` here."""

    def _start(self, scenario: Scenario, seed: int, mode: str) -> None:
        self._core = _Core(self.path, scenario, seed=seed, mode=mode)

    def __call__(self, record: ev.Record) -> None:
        self._core.handlers[type(record)](record)

    def slice_ended(self, t_ms: int) -> None:
        pass  # every record is written as it comes
