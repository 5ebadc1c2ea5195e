"""The MCAP trace writer: an event subscriber (docs/model.md's run, as Foxglove sees it).

Time: ``log_time`` is the scenario's start (read as UTC) plus simulated time, in ns, so the
timeline shows the deployment's real dates; nothing from the wall clock enters the file, and the
same scenario and seed give the same bytes.

Lossless drives (D-1): the drives and stimuli are piecewise linear on the tick grid, so they are
logged only where a slope changes: where an event changed a rate (unless every step goes on as
before), where a variable reaches a bound and the tick before (the last step onto a bound is
partial), and, for a drive whose ideal lies inside its range, around where its deficit turns.
Linear interpolation between the logged points gives every tick's value. Those points are known
only once the segment ends, so messages pass through a small reorder buffer and are written in
non-decreasing log_time.

The MCAP writer itself runs in a second process (:class:`_Sink`): it costs about as much as the
rest of the trace, and on two cores it then runs alongside the simulation.

Crash safety: the file is written as ``<name>.part``, flushed every ``[trace] flush_every`` of
simulated time, finished in :meth:`TraceWriter.close` (the CLI calls it in ``finally`` and after
SIGINT/SIGTERM stop the run), and renamed to ``<name>`` on success.
"""

from __future__ import annotations

import calendar
import contextlib
import multiprocessing as mp
import os
import signal
from bisect import bisect_right
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import orjson
from mcap.writer import CompressionType, Writer

from minisim import __version__
from minisim import events as ev
from minisim.config import Scenario
from minisim.drives import FIXED, advance, to_fixed
from minisim.events import FAILED, LOST
from minisim.spaces import BEHAVIOURS, DRIVES, MOTIVATIONS, PAPER_POLICY, STATE_LABELS
from minisim.trace import schemas as sc

CHUNK_SIZE = 1 << 20
_DEFICITS = tuple(f"deficit_{name}" for name in DRIVES)
_DRAIN_EVERY = 4096


def start_ns(scenario: Scenario) -> int:
    """The scenario's start as ns since the Unix epoch (a naive datetime is read as UTC)."""
    return calendar.timegm(scenario.start.utctimetuple()) * 1_000_000_000


def _ignore(record: ev.Record) -> None:
    pass


class _Segment:
    """A robot's six clock variables from ``tick`` on, at constant per-tick ``rates``."""

    __slots__ = ("tick", "values", "rates")

    def __init__(self, tick: int, values: tuple[int, ...], rates: tuple[int, ...]) -> None:
        self.tick, self.values, self.rates = tick, values, rates


class _Commands:
    """Carries out the writer commands (``channel``, ``messages``, ``flush``, ``finish``) on an
    MCAP file; in the sink process, or in-process where no child process may be started."""

    def __init__(
        self,
        part: str,
        library: str,
        t0: int,
        metadata: dict[str, str],
        attachments: tuple[tuple[str, bytes], ...],
    ) -> None:
        self._file = open(part, "wb")  # noqa: SIM115 - closed by finish()
        writer = self._writer = Writer(
            self._file, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD
        )
        writer.start(profile="", library=library)
        writer.add_metadata("minisim", metadata)
        for name, data in attachments:
            writer.add_attachment(t0, t0, name, "application/toml", data)
        self._schemas: dict[str, int] = {}
        self._channels: dict[int, int] = {}

    def __call__(self, command: tuple) -> bool:
        """Execute one command; False once it was ``finish``."""
        kind = command[0]
        writer = self._writer
        if kind == "messages":
            add, channels = writer.add_message, self._channels
            # The MCAP sequence number is the message's emission order in the run.
            for log_ns, seq, cid, data in command[1]:
                add(channels[cid], log_ns, data, log_ns, seq)
        elif kind == "channel":
            _, cid, topic, title, schema = command
            if title not in self._schemas:
                self._schemas[title] = writer.register_schema(title, "jsonschema", schema)
            self._channels[cid] = writer.register_channel(topic, "json", self._schemas[title])
        elif kind == "flush":
            writer.flush()
        else:  # "finish"
            self.finish()
            return False
        return True

    def finish(self) -> None:
        if not self._file.closed:
            self._writer.finish()
            self._file.close()


def _sink_main(
    conn: Connection,
    inherited: Connection | None,
    part: str,
    library: str,
    t0: int,
    metadata: dict[str, str],
    attachments: tuple[tuple[str, bytes], ...],
) -> None:
    """The writing process: owns the MCAP writer and carries out the parent's commands.

    It ignores SIGINT/SIGTERM (the parent decides when the run ends) and, if the parent dies
    (the pipe closes), finishes the file it has, left as ``.part`` for ``minisim recover``.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if inherited is not None:
        # A forked child holds a copy of the parent's end of the pipe: closed, so that the
        # parent's death reaches recv() as EOF instead of leaving this process waiting forever.
        inherited.close()
    commands = _Commands(part, library, t0, metadata, attachments)
    try:
        while commands(conn.recv()):
            pass
    except EOFError:
        pass
    commands.finish()


class _Sink:
    """The MCAP writer in a process of its own.

    mcap-python's ``add_message`` costs ~3.5 µs here, about as much as the rest of the trace;
    in a second process it runs alongside the simulation. Commands go through a pipe in batches,
    in the order an in-process writer would have executed them, so the bytes are the same. A
    daemon process (a worker of a process pool, of Gymnasium's AsyncVectorEnv) may not start
    children: there the commands run in-process, to the same bytes.
    """

    def __init__(
        self,
        part: Path,
        library: str,
        t0: int,
        metadata: dict[str, str],
        attachments: tuple[tuple[str, bytes], ...],
    ) -> None:
        args = (str(part), library, t0, metadata, attachments)
        self._local: _Commands | None = None
        if mp.current_process().daemon:
            self._local = _Commands(*args)
            return
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        self._conn, child = ctx.Pipe()
        inherited = self._conn if ctx.get_start_method() == "fork" else None
        self._process = ctx.Process(
            target=_sink_main,
            args=(child, inherited, *args),
            name="minisim-trace-writer",
            daemon=True,
        )
        self._process.start()
        child.close()

    def send(self, command: tuple) -> None:
        if self._local is not None:
            self._local(command)
        else:
            self._conn.send(command)

    def finish(self) -> None:
        """Have the process finish the file, and wait for it."""
        if self._local is not None:
            self._local.finish()
            return
        with contextlib.suppress(OSError):  # it is gone already: the exit code says how
            self._conn.send(("finish",))
        self._conn.close()
        self._process.join()
        if self._process.exitcode != 0:
            raise OSError(f"the trace writer process failed (exit code {self._process.exitcode})")


class TraceWriter:
    """Writes every record of a run to ``path`` (via ``path.part``). Use as a subscriber."""

    def __init__(self, path: Path | str, scenario: Scenario, *, seed: int, mode: str) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.scenario, self.mode = scenario, mode
        self._t0 = start_ns(scenario)
        model = scenario.model
        self._tick_ms = model.tick_ms
        bounded = (*model.drives, *model.stimuli)  # the clock's six variables, in its order
        self._lo = [to_fixed(x.low) for x in bounded]
        self._hi = [to_fixed(x.high) for x in bounded]
        self._ideal = [to_fixed(d.ideal) for d in model.drives]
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
            attachments.append((name, scenario.source_text.encode()))
        for path, text in scenario.extends_sources:
            attachments.append((Path(path).name, text.encode()))
        self._sink = _Sink(
            self.part, f"minisim {__version__}", self._t0, metadata, tuple(attachments)
        )
        self._channels: dict[str, int] = {}
        self._buffer: list[tuple[int, int, int, bytes]] = []
        self._seq = 0
        self._robots: list[str] = []
        self._first_robot = ""
        self._segments: dict[str, _Segment] = {}
        self._previous: dict[str, tuple[_Segment, int]] = {}
        self._next_sample: dict[str, int] = {}
        self._perceived: dict[str, dict[str, bool]] = {}
        self._with_robot: dict[str, bool] = {}  # person: truly with the robot
        self.messages = 0
        self._closed = False
        self._handlers = {
            ev.RunStarted: self._run_started,
            ev.RunEnded: self._run_ended,
            ev.Drives: self._drives,
            ev.Presence: self._presence,
            ev.Perception: self._perception,
            ev.Music: self._music,
            ev.Decision: self._decision,
            ev.BehaviourStarted: self._behaviour_started,
            ev.BehaviourEnded: self._behaviour_ended,
            ev.LearnerStep: self._learner_step,
            ev.QTable: self._qtable,
            ev.Sample: _ignore,  # the lossless drives already give the wellbeing at every tick
        }

    # ------------------------------------------------------------------ subscriber
    def __call__(self, record: ev.Record) -> None:
        self._handlers[type(record)](record)

    # ------------------------------------------------------------------ writing
    def _channel(self, topic: str, schema: dict[str, Any]) -> int:
        """The channel of ``topic``, registered (with its schema) on first use."""
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channels[topic] = len(self._channels)
            self._sink.send(("channel", cid, topic, schema["title"], orjson.dumps(schema)))
        return cid

    def _put(self, t_ms: int, topic: str, schema: dict[str, Any], message: dict[str, Any]) -> None:
        cid = self._channels.get(topic)
        if cid is None:
            cid = self._channel(topic, schema)
        self._seq = seq = self._seq + 1
        buffer = self._buffer
        buffer.append((self._t0 + t_ms * 1_000_000, seq, cid, orjson.dumps(message)))
        if len(buffer) >= _DRAIN_EVERY:
            self._drain()

    def _log(self, t_ms: int, robot: str, level: int, text: str) -> None:
        ns = self._t0 + t_ms * 1_000_000
        message = {
            "timestamp": {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000},
            "level": level,
            "message": text,
            "name": robot,
            "file": "",
            "line": 0,
        }
        self._put(t_ms, self._topic(robot, "/log"), sc.LOG_SCHEMA, message)

    def _topic(self, robot: str, topic: str) -> str:
        return sc.robot_topic(self.mode, robot, topic)

    def _watermark_ms(self) -> int:
        """No message still to come has an earlier time than this: every robot has an open drive
        segment from t = 0 on, its points are not yet written, and its later records come later
        still. (In twins mode the robots' records interleave slice by slice: the slowest rules.)
        """
        segments = self._segments
        if len(segments) < len(self._robots):
            return 0
        return min(seg.tick for seg in segments.values()) * self._tick_ms

    def _drain(self, everything: bool = False) -> None:
        buffer = self._buffer
        buffer.sort()
        if everything:
            cut = len(buffer)
        else:
            limit = self._t0 + self._watermark_ms() * 1_000_000
            cut = bisect_right(buffer, (limit, float("inf")))
        if cut:
            self._sink.send(("messages", buffer[:cut]))
        self.messages += cut
        del buffer[:cut]

    def _maybe_flush(self, t_ms: int) -> None:
        if t_ms < self._next_flush:
            return  # the watermark is never later than the latest record
        mark = self._watermark_ms()
        if mark >= self._next_flush:
            self._drain()
            self._sink.send(("flush",))
            while self._next_flush <= mark:
                self._next_flush += self._flush_every

    # ------------------------------------------------------------------ drives (lossless)
    def _drives(self, r: ev.Drives) -> None:
        tick = r.t_ms // self._tick_ms
        seg = self._segments.get(r.robot)
        if seg is not None and seg.tick == tick:
            seg.rates = r.rates_fp  # same tick, same values: only the slope from here changes
            return
        if seg is not None:
            self._close_segment(r.robot, seg, tick)
        self._segments[r.robot] = _Segment(tick, r.values_fp, r.rates_fp)
        self._maybe_flush(r.t_ms)

    def _close_segment(self, robot: str, seg: _Segment, until: int, last: bool = False) -> None:
        """Log the points of ``seg`` in ticks [seg.tick, until) (and at ``until - 1`` if ``last``:
        the run's final tick ends every path)."""
        v, r, lo, hi, ideals = seg.values, seg.rates, self._lo, self._hi, self._ideal
        start, span = seg.tick, until - seg.tick
        drive_ticks: set[int] = set()
        stim_ticks: set[int] = set()
        prev = self._previous.get(robot)
        self._previous[robot] = (seg, span)
        # drives.advance and ticks_to_bound, inlined: this runs at every change of slope.
        for i in range(6):
            x0, ri, lo_i, hi_i = v[i], r[i], lo[i], hi[i]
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
            self._put_drives(robot, tick * tick_ms, seg, tick - start)
        for tick in sorted(stim_ticks):
            self._put_stimuli(robot, tick * tick_ms, seg, tick - start)
        if self._sample_ms:
            self._samples(robot, seg, until)

    def _samples(self, robot: str, seg: _Segment, until: int) -> None:
        # [trace] drives_hz: regular samples; a sample between ticks holds the last tick's value.
        t = self._next_sample.get(robot, 0)
        end = until * self._tick_ms
        while t < end:
            if t >= seg.tick * self._tick_ms:
                k = t // self._tick_ms - seg.tick
                self._put_drives(robot, t, seg, k)
                self._put_stimuli(robot, t, seg, k)
            t += self._sample_ms
        self._next_sample[robot] = t

    def _at(self, seg: _Segment, i: int, k: int) -> int:
        return advance(seg.values[i], seg.rates[i], k, self._lo[i], self._hi[i])

    def _put_drives(self, robot: str, t_ms: int, seg: _Segment, k: int) -> None:
        x = [self._at(seg, i, k) for i in range(4)]
        d = [abs(x[i] - self._ideal[i]) / FIXED for i in range(4)]
        message = {
            DRIVES[0]: x[0] / FIXED,
            DRIVES[1]: x[1] / FIXED,
            DRIVES[2]: x[2] / FIXED,
            DRIVES[3]: x[3] / FIXED,
            _DEFICITS[0]: d[0],
            _DEFICITS[1]: d[1],
            _DEFICITS[2]: d[2],
            _DEFICITS[3]: d[3],
            "wellbeing": 100.0 - (d[0] + d[1] + d[2] + d[3]) / 4,
        }
        self._put(t_ms, self._topic(robot, "/drives"), sc.DRIVES_SCHEMA, message)

    def _put_stimuli(self, robot: str, t_ms: int, seg: _Segment, k: int) -> None:
        message = {"user": self._at(seg, 4, k) / FIXED, "music": self._at(seg, 5, k) / FIXED}
        self._put(t_ms, self._topic(robot, "/stimuli"), sc.STIMULI_SCHEMA, message)

    # ------------------------------------------------------------------ other records
    def _run_started(self, r: ev.RunStarted) -> None:
        self._robots = list(r.robots)
        self._first_robot = self._robots[0]
        for robot in self._robots:
            self._perceived[robot] = {"user": False, "music": False}
            self._log(
                0,
                robot,
                sc.INFO,
                f"run of {r.scenario} started: seed {r.seed}, "
                f"{r.mode} mode, learners {', '.join(r.learners)}",
            )

    def _run_ended(self, r: ev.RunEnded) -> None:
        end_tick = r.t_ms // self._tick_ms
        for robot, seg in self._segments.items():
            self._close_segment(robot, seg, end_tick + 1, last=True)
            how = "interrupted" if r.interrupted else "ended"
            self._log(r.t_ms, robot, sc.WARNING if r.interrupted else sc.INFO, f"run {how}")
        self._segments.clear()

    def _presence(self, r: ev.Presence) -> None:
        # The people are the same in every twin's household: log them once.
        if r.robot != self._first_robot:
            return
        self._with_robot[r.person] = r.present
        with_robot = [p for p, there in self._with_robot.items() if there]
        message = {
            "person": r.person,
            "present": r.present,
            "count": r.count,
            "someone_with_robot": r.count > 0,
            "people_with_robot": ", ".join(with_robot),
        }
        self._put(r.t_ms, sc.PRESENCE_TOPIC, sc.PRESENCE_SCHEMA, message)
        verb = "arrives" if r.present else "leaves"
        self._log(r.t_ms, r.robot, sc.INFO, f"{r.person} {verb} ({r.count} with the robot)")

    def _perception(self, r: ev.Perception) -> None:
        now = self._perceived[r.robot]
        now[r.sensor] = r.perceived
        message = {
            "sensor": r.sensor,
            "perceived": r.perceived,
            "truth": r.truth,
            "error": r.error,
            "user": now["user"],
            "music": now["music"],
        }
        self._put(r.t_ms, self._topic(r.robot, "/perception"), sc.PERCEPTION_SCHEMA, message)

    def _music(self, r: ev.Music) -> None:
        self._put(r.t_ms, self._topic(r.robot, "/music_player"), sc.MUSIC_SCHEMA, {"on": r.on})
        self._log(r.t_ms, r.robot, sc.INFO, f"music player {'on' if r.on else 'off'}")

    def _decision(self, r: ev.Decision) -> None:
        message = dict(zip(MOTIVATIONS, r.motivations, strict=True))
        message.update(
            dominant=r.dominant,
            dominant_name=MOTIVATIONS[r.dominant],
            state=r.state,
            state_name=STATE_LABELS[r.state],
            wellbeing=r.wellbeing,
        )
        self._put(r.t_ms, self._topic(r.robot, "/motivations"), sc.MOTIVATIONS_SCHEMA, message)

    def _behaviour_started(self, r: ev.BehaviourStarted) -> None:
        message = {
            "event": "start",
            "behaviour": r.behaviour,
            "behaviour_name": BEHAVIOURS[r.behaviour],
            "state": max(r.state, 0),
            "state_name": STATE_LABELS[r.state] if r.state >= 0 else "",
            "feasible": r.feasible,
            "outcome": "running",
            "duration_s": 0.0,
            "reward": 0.0,
            "next_state": -1,
        }
        self._put(r.t_ms, self._topic(r.robot, "/behaviour"), sc.BEHAVIOUR_SCHEMA, message)

    def _behaviour_ended(self, r: ev.BehaviourEnded) -> None:
        message = {
            "event": "end",
            "behaviour": r.behaviour,
            "behaviour_name": BEHAVIOURS[r.behaviour],
            "state": r.state,
            "state_name": STATE_LABELS[r.state],
            "feasible": r.outcome != FAILED,
            "outcome": r.outcome,
            "duration_s": r.duration_ms / 1000,
            "reward": r.reward,
            "next_state": r.next_state,
        }
        self._put(r.t_ms, self._topic(r.robot, "/behaviour"), sc.BEHAVIOUR_SCHEMA, message)
        if r.outcome in (FAILED, LOST):
            why = "its needs were missing at the start" if r.outcome == FAILED else "lost its needs"
            self._log(r.t_ms, r.robot, sc.INFO, f"{BEHAVIOURS[r.behaviour]} {r.outcome}: {why}")

    def _learner_step(self, r: ev.LearnerStep) -> None:
        message = {
            "state": r.state,
            "action": r.action,
            "action_name": BEHAVIOURS[r.action],
            "reward": r.reward,
            "next_state": r.next_state,
            "q_before": r.q_before,
            "q_after": r.q_after,
            "alpha": r.alpha,
            "temperature": 0.0 if r.temperature is None else r.temperature,
            "planning_updates": r.planning_updates,
        }
        self._put(r.t_ms, sc.learner_topic(r.learner, "step"), sc.LEARNER_STEP_SCHEMA, message)

    def _qtable(self, r: ev.QTable) -> None:
        rows = []
        for s, row in enumerate(r.q):
            entry: dict[str, Any] = {"state": STATE_LABELS[s]}
            entry.update(zip(BEHAVIOURS, row, strict=True))
            entry["greedy"] = BEHAVIOURS[row.index(max(row))]
            entry["paper"] = BEHAVIOURS[PAPER_POLICY[s]]
            rows.append(entry)
        self._put(r.t_ms, sc.learner_topic(r.learner, "qtable"), sc.QTABLE_SCHEMA, {"rows": rows})

    # ------------------------------------------------------------------ the end
    def close(self, success: bool = True) -> Path:
        """Write what is buffered, finish the file and, on success, rename it from ``.part``.

        Returns the path of the file left on disk.
        """
        if self._closed:
            return self.path if success else self.part
        self._closed = True
        try:
            self._drain(everything=True)
        finally:
            self._sink.finish()
        if success:
            os.replace(self.part, self.path)
            return self.path
        return self.part

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(success=exc_type is None)
