"""The lossless drive points (D-1): where the trace logs the drives and stimuli, and how.

The drives and stimuli are piecewise linear on the tick grid, so they are logged only where a
slope changes: where an event changed a rate (unless every step goes on as before), where a
variable reaches a bound and the tick before (the last step onto a bound is partial), and, for a
drive whose ideal lies inside its range, around where its deficit turns. Linear interpolation
between the logged points gives every tick's value. Closed segments are kept and their points
found many at a time (:mod:`.kinks`, the same rule as :meth:`_DrivePoints._close_segment`,
which still serves ``[trace] drives_hz`` and the run's last segment): the same messages, and in
shared mode the same bytes.

A part of the writer's core (:class:`.core._Core`, which inherits it): the points go to the
core's reorder buffer (``_buffer``, ``_drain``), and an hour that ends with a segment has its
overview written (``_overview``, :mod:`.record_messages`) once its points are known.
"""

from __future__ import annotations

import numpy as np

from minisim import events as ev
from minisim.model.config import Scenario
from minisim.model.drives import FIXED, to_fixed
from minisim.model.spaces import DRIVES
from minisim.trace import kinks
from minisim.trace import messages as msg
from minisim.trace.overview import HOUR
from minisim.trace.robot_state import _Robot, _Segment

assert DRIVES == ("tiredness", "boredom", "social", "knowledge")  # spelt out in _put_drives
#: Eq. 10's wellbeing, 100 - mean deficit, in fixed point times 4: computed from the exact
#: integers, each wellbeing is the float nearest its exact value (10.2, not 10.200000000000003,
#: which is what a viewer's legend would print).
_WELL_FP = 400 * FIXED
_ZEROS = (0,) * 12  # a first segment's "previous" values and rates
_DEFER = 2048  # closed segments whose points are found together, at most


class _DrivePoints:
    """The core's handler of :class:`ev.Drives` records and the drive points it logs."""

    def _init_drive_points(self, scenario: Scenario) -> None:
        """The clock's bounds and the drives' ideals (fixed point); no segment deferred yet."""
        model = scenario.model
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
        ns_d = ns[d].tolist()
        self._buffer += zip(ns_d, cids.tolist(), data, strict=True)
        window = msg.json_lines(list(map(msg.DrivesWindowPoint, *columns[:4], columns[8])))
        self._to_last_hour("drives", owner_d, ns_d, window)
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
        ns_st = ns[st].tolist()
        self._buffer += zip(ns_st, cids.tolist(), data, strict=True)
        self._to_last_hour("stimuli", owner[st], ns_st, data)

    def _to_last_hour(self, series: str, owner: np.ndarray, ns: list[int], data: list) -> None:
        """A batch of points to their robots' ``/last_hour`` series (:mod:`.last_hour`)."""
        robots = self._robot_list
        if len(robots) == 1:
            getattr(robots[0].last_hour, series).extend(ns, data)
            return
        for robot in robots:
            mine = np.flatnonzero(owner == robot.index).tolist()
            if mine:
                getattr(robot.last_hour, series).extend(
                    [ns[i] for i in mine], [data[i] for i in mine]
                )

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
        x0, x1, x2, x3 = x0 / FIXED, x1 / FIXED, x2 / FIXED, x3 / FIXED
        message = msg.DrivePoint(x0, x1, x2, x3, d0, d1, d2, d3, wellbeing)
        buffer = self._buffer
        ns = self._t0 + t_ms * 1_000_000
        buffer.append((ns, robot.drives, msg.encode(message)))
        robot.last_hour.drives.add(ns, msg.encode(msg.DrivesWindowPoint(x0, x1, x2, x3, wellbeing)))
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
        ns, data = self._t0 + t_ms * 1_000_000, msg.encode(message)
        buffer.append((ns, robot.stimuli, data))
        robot.last_hour.stimuli.add(ns, data)
        if len(buffer) >= self._drain_at:
            self._drain()
