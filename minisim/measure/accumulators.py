"""Containers of streaming figures whose memory does not grow with a run (issue 14, item 8): a
float sum bit for bit equal to the builtin ``sum`` of the values added (:class:`RunningSum`), and an
append-only series of floats that spills to an unnamed temporary file (:class:`SpilledSeries`, read
back in chunks; a slice is a lazy :class:`SeriesView`).

Kept apart from :mod:`minisim.measure.tally`, which says what a run's figures are; this module
only holds them.
"""

from __future__ import annotations

import sys
import tempfile
from array import array
from collections.abc import Iterator, Sequence
from typing import Any, overload

#: Values a :class:`SpilledSeries` keeps in memory before it writes them to its file (16 KB).
SPILL_VALUES = 2048
#: Values read back from a file at a time (64 KB).
READ_VALUES = 8192
_ITEM = array("d").itemsize

#: Whether the builtin ``sum`` of floats compensates (Neumaier, since Python 3.12): what
#: :class:`RunningSum` and the tally's inlined additions follow.
NEUMAIER = sys.version_info >= (3, 12)


class RunningSum:
    """A float sum that equals ``sum(values)`` over the values added, in order, to the last bit:
    the builtin's plain addition before Python 3.12, its Neumaier compensation since."""

    __slots__ = ("_c", "_total", "n")

    def __init__(self) -> None:
        self._total = 0.0
        self._c = 0.0
        self.n = 0

    if NEUMAIER:

        def add(self, x: float) -> None:
            self.n += 1
            total = self._total
            t = total + x
            if abs(total) >= abs(x):
                self._c += (total - t) + x
            else:
                self._c += (x - t) + total
            self._total = t

    else:

        def add(self, x: float) -> None:
            self.n += 1
            self._total += x

    def copy(self) -> RunningSum:
        out = RunningSum()
        out._total, out._c, out.n = self._total, self._c, self.n
        return out

    @property
    def value(self) -> float:
        c = self._c
        # As the builtin: the compensation is added only if it is finite and non-zero.
        return self._total + c if c and c - c == 0.0 else self._total

    def mean(self) -> float | None:
        """``sum / count``, None if nothing was added."""
        return self.value / self.n if self.n else None


class SpilledSeries(Sequence[float]):
    """An append-only series of floats whose memory does not grow with its length: the newest
    :data:`SPILL_VALUES` values in memory, older ones in an unnamed temporary file.

    It reads like a list where D-14's metrics need it to (:func:`len`, iteration either way,
    indexing; a slice is a lazy :class:`SeriesView`), each pass reading the file in chunks of
    ``read`` values. A full disk raises :class:`OSError` from :meth:`append`, as any write would.
    """

    __slots__ = ("_buf", "_file", "_on_disk", "_read_values", "_spill_values")

    def __init__(self, *, spill: int = SPILL_VALUES, read: int = READ_VALUES) -> None:
        if spill < 1 or read < 1:
            raise ValueError(f"spill and read must be >= 1, got {spill} and {read}")
        self._spill_values, self._read_values = spill, read
        self._buf = array("d")
        self._file: Any = None
        self._on_disk = 0

    def append(self, x: float) -> None:
        buf = self._buf
        buf.append(x)
        if len(buf) >= self._spill_values:
            self._spill()

    def _spill(self) -> None:
        try:
            f = self._file
            if f is None:
                # Open for the series' life (closed by close() or with it): not a with-block.
                f = self._file = tempfile.TemporaryFile(prefix="minisim-series-")  # noqa: SIM115
            f.seek(self._on_disk * _ITEM)
            self._buf.tofile(f)
            f.flush()
        except OSError as exc:
            # An unnamed file has no name to report: say where it was and what it is for.
            raise OSError(
                exc.errno,
                f"{exc.strerror or exc} (a long run keeps D-14's series in temporary files "
                "there: free space or point TMPDIR elsewhere)",
                tempfile.gettempdir(),
            ) from exc
        self._on_disk += len(self._buf)
        self._buf = array("d")

    def __len__(self) -> int:
        return self._on_disk + len(self._buf)

    def chunks(self, start: int = 0, stop: int | None = None) -> Iterator[array]:
        """The values of ``[start, stop)`` in order, as arrays of at most :data:`READ_VALUES`."""
        n = len(self)
        stop = n if stop is None else min(stop, n)
        i = max(0, start)
        while i < stop and i < self._on_disk:
            j = min(stop, self._on_disk, i + self._read_values)
            yield self._read(i, j)
            i = j
        if i < stop:
            yield self._buf[i - self._on_disk : stop - self._on_disk]

    def _read(self, i: int, j: int) -> array:
        out = array("d")
        self._file.seek(i * _ITEM)
        out.fromfile(self._file, j - i)
        return out

    def __iter__(self) -> Iterator[float]:
        for chunk in self.chunks():
            yield from chunk

    def __reversed__(self) -> Iterator[float]:
        stop = len(self)
        while stop > 0:
            start = max(0, stop - self._read_values)
            for chunk in reversed(list(self.chunks(start, stop))):
                yield from reversed(chunk)
            stop = start

    @overload
    def __getitem__(self, index: int) -> float: ...
    @overload
    def __getitem__(self, index: slice) -> SeriesView: ...
    def __getitem__(self, index: int | slice) -> float | SeriesView:
        n = len(self)
        if isinstance(index, slice):
            start, stop, step = index.indices(n)
            if step != 1:
                raise ValueError("a SpilledSeries slices with step 1 only")
            return SeriesView(self, start, max(start, stop))
        i = index + n if index < 0 else index
        if not 0 <= i < n:
            raise IndexError("series index out of range")
        if i >= self._on_disk:
            return self._buf[i - self._on_disk]
        return self._read(i, i + 1)[0]

    def close(self) -> None:
        """Drop the file (the series reads as empty afterwards)."""
        if self._file is not None:
            self._file.close()
            self._file = None
        self._buf = array("d")
        self._on_disk = 0


class SeriesView(Sequence[float]):
    """``series[start:stop]`` of a :class:`SpilledSeries`, read when iterated."""

    __slots__ = ("_series", "_start", "_stop")

    def __init__(self, series: SpilledSeries, start: int, stop: int) -> None:
        self._series, self._start, self._stop = series, start, stop

    def __len__(self) -> int:
        return self._stop - self._start

    def __iter__(self) -> Iterator[float]:
        for chunk in self._series.chunks(self._start, self._stop):
            yield from chunk

    def __getitem__(self, index):  # type: ignore[override]
        return list(self)[index]
