"""``/last_hour``: the drives, motivations and stimuli of the hour before each ten-minute
mark, in one message, so that a viewer shows the hour around any time it jumps to without
loading the whole run.

Why: a Lichtblick Plot loads a topic's every message over the whole run before it draws, and
five days of ``/drives``, ``/motivations`` and ``/stimuli`` (67,000 messages) take it 20 s or
more, then show a solid band. A Plot in *current custom* mode draws the arrays of the latest
message instead: one message, whatever the length of the run. The points are those of the
lossless topics (the same values, so the lines are exact); each also carries ``clock_h``, the
wall-clock hour of the window's first day (14.5 is 14:30; a window that crosses midnight runs
past 24), which is the plot's x axis.

Built from the messages as they are written (in log-time order), in the writer's core; its
messages go to a lane of their own (:data:`.schemas.WINDOW_LANE`), so nothing that reads the
other topics reads them.
"""

from __future__ import annotations

import datetime as dt
from bisect import bisect_left, bisect_right

#: A window message every ten simulated minutes (the Q tables' period too) ...
EVERY_MS = 10 * 60_000
#: ... holding the hour before it.
SPAN_MS = 60 * 60_000
_HOUR_MS, _DAY_MS = 3_600_000, 86_400_000
_TRIM = 4096  # points dropped from a series' front at a time


class _Series:
    """One lossless topic's messages, in time (their log ns and bytes), and those of the
    windows to come formatted as window points with the clock of the day the windows now start
    on: each point is formatted once a day, not once per window (it is in six)."""

    __slots__ = ("times", "datas", "texts", "day", "lo")

    def __init__(self) -> None:
        self.times: list[int] = []
        self.datas: list[bytes] = []
        self.texts: list[bytes] = []  # the first len(texts) points, formatted for ``day``
        self.day = -1
        self.lo = 0  # points before this are older than every window still to come

    def add(self, ns: int, data: bytes) -> None:
        """A point (its JSON without the clock), as it is made: usually after the ones before
        it in time; one made out of order is put in its place."""
        times = self.times
        if not times or ns >= times[-1]:
            times.append(ns)
            self.datas.append(data)
            return
        i = bisect_right(times, ns)
        times.insert(i, ns)
        self.datas.insert(i, data)
        del self.texts[i:]

    def extend(self, times: list[int], datas: list[bytes]) -> None:
        """Points made together, in time."""
        if times and (not self.times or times[0] >= self.times[-1]):
            self.times += times
            self.datas += datas
        else:
            for ns, data in zip(times, datas, strict=True):
                self.add(ns, data)

    def window(self, start_ns: int, end_ns: int, day: int, t0_ns: int, offset_h: float) -> bytes:
        """The points in [start, end] as a JSON array's items, their clock hours those of
        ``day`` (``offset_h`` at ``t0_ns``); forgets the points no later window holds."""
        times = self.times
        lo = bisect_left(times, start_ns, lo=self.lo)
        hi = bisect_right(times, end_ns, lo=lo)
        if lo > _TRIM:
            del times[:lo], self.datas[:lo], self.texts[:lo]
            lo, hi = 0, hi - lo
        self.lo = lo
        texts = self.texts
        if day != self.day:
            self.day = day
            del texts[lo:]
        if len(texts) < hi:
            self._format(len(texts), hi, t0_ns, offset_h)
        return b",".join(texts[lo:hi])

    def _format(self, a: int, b: int, t0_ns: int, offset_h: float) -> None:
        """Points a..b-1 as ``{"clock_h":x,...}``: the clock, then the message's fields."""
        times, datas, append = self.times, self.datas, self.texts.append
        per_ns = 1 / 3.6e12
        for i in range(a, b):
            h = offset_h + (times[i] - t0_ns) * per_ns
            append(b'{"clock_h":%.5f,%s' % (h, datas[i][1:]))


class LastHour:
    """The ``/last_hour`` messages of one robot: the writer adds each point of its lossless
    topics to :attr:`drives`, :attr:`motivations` and :attr:`stimuli` as it makes the
    message, then :meth:`due` gives the windows that end before a time (the watermark: every
    point up to then is made)."""

    def __init__(self, channel: int, t0_ns: int, start: dt.datetime) -> None:
        self.channel = channel
        self.drives, self.motivations, self.stimuli = _Series(), _Series(), _Series()
        self._named = (
            (b"drives", self.drives),
            (b"motivations", self.motivations),
            (b"stimuli", self.stimuli),
        )
        self._t0 = t0_ns
        self._start = start
        self._start_clock_ms = (
            (start.hour * 60 + start.minute) * 60_000 + start.second * 1000
        ) + start.microsecond // 1000
        self._next_ms = EVERY_MS

    def due(self, before_ns: int) -> list[tuple[int, int, bytes]]:
        """The windows that end before ``before_ns`` (every message up to their end fed)."""
        out = []
        while self._t0 + self._next_ms * 1_000_000 < before_ns:
            out.append(self._message(self._next_ms))
            self._next_ms += EVERY_MS
        return out

    def finish(self, last_ns: int) -> list[tuple[int, int, bytes]]:
        """The windows up to the run's last message (at ``last_ns``), and one ending at it: a
        jump to the end of the run shows its last hour."""
        out = self.due(last_ns + 1)
        end_ms = (last_ns - self._t0) // 1_000_000
        if end_ms > self._next_ms - EVERY_MS:
            out.append(self._message(end_ms))
        return out

    def _message(self, end_ms: int) -> tuple[int, int, bytes]:
        start_ms = max(0, end_ms - SPAN_MS)
        # Clock hours of the window's first day: what a user reads off a wall clock.
        day = (self._start_clock_ms + start_ms) // _DAY_MS
        offset_h = self._start_clock_ms / _HOUR_MS - 24 * day
        t0 = self._t0
        start_ns, end_ns = t0 + start_ms * 1_000_000, t0 + end_ms * 1_000_000
        parts = [b'{"start":"', self._clock(start_ms), b'","end":"', self._clock(end_ms), b'"']
        for kind, series in self._named:
            parts += (
                b',"',
                kind,
                b'":[',
                series.window(start_ns, end_ns, day, t0, offset_h),
                b"]",
            )
        parts.append(b"}")
        return end_ns, self.channel, b"".join(parts)

    def _clock(self, t_ms: int) -> bytes:
        when = self._start + dt.timedelta(milliseconds=t_ms)
        return when.strftime("%Y-%m-%d %H:%M:%S").encode()
