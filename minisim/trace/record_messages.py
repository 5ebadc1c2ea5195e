"""The messages of every record but the drives: the run's start and end, behaviours, the
learners' steps, motivations, presence, perception, music, Q tables, the log and the overview's
periods.

Fewer, richer messages: one ``/behaviour`` message per decision (the behaviour that starts and
the one that ended at that instant) and one ``/learners/step`` per decision (every learner's
update), instead of two and three. The frequent messages are msgspec Structs made from their
schemas (:mod:`.messages`), encoded in C.

A part of the writer's core (:class:`.core._Core`, which inherits it): the messages go to the
core's reorder buffer (``_put``, ``_put_encoded``) on the channels it registers (``_channel``).
"""

from __future__ import annotations

import datetime as dt
from itertools import chain
from typing import Any

import numpy as np
import orjson

from minisim import events as ev
from minisim.events import FAILED, LOST
from minisim.model.spaces import BEHAVIOURS, MOTIVATIONS, PAPER_POLICY, STATE_LABELS
from minisim.trace import messages as msg
from minisim.trace import schemas as sc
from minisim.trace.last_hour import LastHour
from minisim.trace.overview import Overview
from minisim.trace.robot_state import _Robot

_SENSORS = {"user": 0, "music": 1}
_PAPER_NAMES = [BEHAVIOURS[b] for b in PAPER_POLICY]
_NO_END = msg.BehaviourEnd(-1, "", -1, "", -1, "", 0.0, 0.0)  # "ended" when none ended
#: Zero-padded numbers for the log's clock, looked up: format specs cost five times as much.
_TWO = [f"{i:02d}" for i in range(100)]
_THREE = [f"{i:03d}" for i in range(1000)]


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


class _RecordMessages:
    """The core's handlers of every record but :class:`ev.Drives`, and the messages they log."""

    def _init_record_messages(self) -> None:
        """What the messages carry from one record to the next: nothing yet."""
        self._first_robot = ""
        self._learners: tuple[str, ...] = ()
        self._with_robot: dict[str, bool] = {}  # person: truly with the robot
        self._qtables: dict[str, int] = {}  # learner: its Q-table channel
        self._dates: dict[int, str] = {}  # day since the epoch: its date, as the log shows it
        self._windows: list[LastHour] = []  # each robot's /last_hour, in robot order

    # ------------------------------------------------------------------ the log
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
            robot.last_hour = LastHour(
                channel(topic(name, sc.LAST_HOUR_TOPIC), sc.LAST_HOUR_SCHEMA),
                self._t0,
                self.scenario.start,
            )
            self._windows.append(robot.last_hour)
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
        m0, m1, m2, m3 = nine(m0), nine(m1), nine(m2), nine(m3)
        dominant = r.dominant
        message = msg.Motivations(
            m0,
            m1,
            m2,
            m3,
            dominant,
            MOTIVATIONS[dominant],
            r.next_state,
            STATE_LABELS[r.next_state],
            nine(r.wellbeing),
        )
        self._put_encoded(r.t_ms, robot.motivations, msg.encode(message))
        robot.last_hour.motivations.add(
            self._t0 + r.t_ms * 1_000_000, msg.encode(msg.MotivationsWindowPoint(m0, m1, m2, m3))
        )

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
