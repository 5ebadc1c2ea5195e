"""Reading a finished trace chunk by chunk, through damage: what ``minisim inspect`` and
``minisim plot`` read.

mcap's reader stops at the first damaged chunk with whatever its decompressor raised (one
flipped byte is a ``ZstdError`` traceback). :class:`Trace` finds every chunk from the file's
summary, first checked against the footer's CRC, and takes each chunk whole or not at all with
the checks :mod:`minisim.trace.recover` makes (its framing against its index, its size, its zstd
frame checksum or its CRC): a damaged chunk is skipped and kept as a :class:`Damage` (its byte
offset and the span of the run its messages cover), and every other chunk is read. A file
without an intact summary (cut short, a killed run's ``.part``, its footer or summary damaged) is
refused with a :class:`TraceError` that points at ``minisim recover``, which walks the data
section instead and writes a complete copy of what it holds.
"""

from __future__ import annotations

import datetime as dt
import io
import os
import struct
import zlib
from collections import Counter
from collections.abc import Collection, Iterator
from pathlib import Path
from types import TracebackType

import attrs
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.records import (
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)

from minisim.trace.mcapfile import MAGIC
from minisim.trace.recover import _DAMAGE, _decompress

#: The footer record: opcode, length, summary start, summary offset start, summary CRC.
_FOOTER = struct.Struct("<BQQQI")
_RECORD = struct.Struct("<BQ")  # a record's opcode and length
_MESSAGE = struct.Struct("<HIQQ")  # a message's channel, sequence, log time, publish time
#: How many damaged records the warning names one by one.
_NAMED = 3


class TraceError(Exception):
    """The trace cannot be read at all: the message names the file and what is wrong;
    ``why`` is what is wrong alone ("" when the file is no trace at all)."""

    def __init__(self, message: str, why: str = "") -> None:
        super().__init__(message)
        self.why = why


@attrs.frozen
class Damage:
    """A record that could not be read: its byte offset, what it is (``"chunk"``,
    ``"metadata"``), why, and for a chunk the log times (ns) its messages cover."""

    offset: int
    what: str
    why: str
    start_ns: int | None = None
    end_ns: int | None = None

    def describe(self, t0_ns: int) -> str:
        """``the chunk at byte 92368 (1:00:03 to 2:00:00 into the run) is damaged (why)``."""
        span = ""
        if self.start_ns is not None and self.end_ns is not None:
            start, end = _since(self.start_ns - t0_ns), _since(self.end_ns - t0_ns)
            span = f" ({start} to {end} into the run)"
        return f"the {self.what} at byte {self.offset}{span} is damaged ({self.why})"


def _since(ns: int) -> str:
    return str(dt.timedelta(seconds=max(0, ns) // 1_000_000_000))


def run_start_ns(metadata: dict[str, str], fallback: int) -> int:
    """The run's start (its ``minisim`` metadata's ``start``, read as UTC when naive) in ns,
    or ``fallback`` when it has none."""
    try:
        start = dt.datetime.fromisoformat(metadata["start"])
    except (KeyError, TypeError, ValueError):
        return fallback
    if start.tzinfo is None:
        start = start.replace(tzinfo=dt.UTC)
    return round(start.timestamp()) * 1_000_000_000


def summary_damage(path: Path | str) -> str:
    """Why the summary of the finished trace ``path`` cannot be read, or "" when it can (what
    ``minisim recover`` says of a finished trace it copied)."""
    try:
        with Trace(path):
            return ""
    except TraceError as exc:
        return exc.why or str(exc)


def _why(exc: BaseException) -> str:
    if isinstance(exc, _DAMAGE) and not isinstance(exc, MemoryError):
        return str(exc) or type(exc).__name__
    return f"{type(exc).__name__}: {exc}"  # zstandard.ZstdError, lz4's errors


def _stream(data: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(data))


class Trace:
    """A finished trace, open for reading through damage (use it as a context manager).

    Known once open: :attr:`schemas`, :attr:`channels` (by id), :attr:`statistics`,
    :attr:`metadata` (name -> its map), :attr:`attachments` (their names) and
    :attr:`chunk_indexes`, all from the summary. :meth:`messages` reads the chunks; after a full
    pass, :attr:`damage` lists every record that could not be read and :attr:`read_counts`
    how many messages of each channel were.
    """

    def __init__(self, path: Path | str) -> None:
        self.path = Path(path)
        self.damage: list[Damage] = []
        self.read_counts: Counter[int] = Counter()
        self._counted: set[int] = set()  # chunks whose messages are in read_counts
        try:
            self._file = self.path.open("rb")
        except OSError as exc:
            raise TraceError(f"{self.path}: cannot read it ({exc.strerror or exc})") from None
        try:
            self._size = os.fstat(self._file.fileno()).st_size
            self._read_summary()
            self.metadata = self._read_metadata()
        except OSError as exc:
            self._file.close()
            raise TraceError(f"{self.path}: cannot read it ({exc.strerror or exc})") from None
        except BaseException:
            self._file.close()
            raise

    def __enter__(self) -> Trace:
        return self

    def __exit__(
        self,
        kind: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self._file.close()

    # ------------------------------------------------------------------ the summary
    def _refuse(self, why: str) -> TraceError:
        return TraceError(
            f"{self.path}: cannot read the trace: {why}; `minisim recover {self.path}` writes a "
            "complete copy of what it holds",
            why,
        )

    def _read_summary(self) -> None:
        f, size = self._file, self._size
        if size == 0:
            raise TraceError(f"{self.path}: an empty file, not an MCAP trace")
        head = f.read(len(MAGIC))
        if head != MAGIC:
            if head.lstrip()[:1] == b"{":  # a run's summary, most likely
                raise TraceError(
                    f"{self.path}: a JSON file, not an MCAP trace (a run's summary? minisim "
                    "plot draws one; the trace is the .mcap beside it)"
                )
            raise TraceError(f"{self.path}: not an MCAP trace (it does not start with the magic)")
        footer_at = size - len(MAGIC) - _FOOTER.size
        if footer_at < len(MAGIC):
            raise self._refuse("it ends before its footer (cut short?)")
        f.seek(footer_at)
        tail = f.read(_FOOTER.size + len(MAGIC))
        opcode, length, start, _, crc = _FOOTER.unpack_from(tail)
        if tail[_FOOTER.size :] != MAGIC or opcode != Opcode.FOOTER or length != 20:
            raise self._refuse("it does not end with an MCAP footer (a killed run's, cut short?)")
        if start == 0:
            raise self._refuse("it has no summary section")
        if not len(MAGIC) < start <= footer_at:
            raise self._refuse("its footer is damaged")
        f.seek(start)
        summary = f.read(footer_at - start)
        if crc and zlib.crc32(tail[: _FOOTER.size - 4], zlib.crc32(summary)) != crc:
            raise self._refuse("its summary section is damaged (CRC mismatch)")
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self.chunk_indexes: list[ChunkIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        attachments: list[AttachmentIndex] = []
        statistics: Statistics | None = None
        at = 0
        try:
            while at < len(summary):
                opcode, length = _RECORD.unpack_from(summary, at)
                body = summary[at + 9 : at + 9 + length]
                if len(body) != length:
                    raise ValueError("a record runs past the summary's end")
                at += 9 + length
                if opcode == Opcode.SCHEMA:
                    schema = Schema.read(_stream(body))
                    self.schemas[schema.id] = schema
                elif opcode == Opcode.CHANNEL:
                    channel = Channel.read(_stream(body))
                    self.channels[channel.id] = channel
                elif opcode == Opcode.STATISTICS:
                    statistics = Statistics.read(_stream(body))
                elif opcode == Opcode.CHUNK_INDEX:
                    self.chunk_indexes.append(ChunkIndex.read(_stream(body)))
                elif opcode == Opcode.METADATA_INDEX:
                    self._metadata_indexes.append(MetadataIndex.read(_stream(body)))
                elif opcode == Opcode.ATTACHMENT_INDEX:
                    attachments.append(AttachmentIndex.read(_stream(body)))
        except _DAMAGE as exc:
            raise self._refuse(f"its summary section is damaged ({_why(exc)})") from None
        if statistics is None:
            raise self._refuse("its summary has no statistics")
        if statistics.message_count and not self.chunk_indexes:
            raise self._refuse("its summary indexes no chunk")
        self.statistics = statistics
        self.chunk_indexes.sort(key=lambda c: c.chunk_start_offset)
        self.attachments = [a.name for a in sorted(attachments, key=lambda a: a.offset)]

    def _record(self, offset: int, length: int, opcode: int) -> bytes:
        """The body of the record of ``opcode`` its index places at ``offset`` (``length``
        bytes with its opcode and length); ValueError if it is not there."""
        if offset < len(MAGIC) or length < 9 or offset + length > self._size:
            raise ValueError("its index points outside the file")
        self._file.seek(offset)
        data = self._file.read(length)
        found, body_length = _RECORD.unpack_from(data)
        if found != opcode or body_length != length - 9:
            raise ValueError("its record header does not match its index")
        return data[9:]

    def _read_metadata(self) -> dict[str, dict[str, str]]:
        out: dict[str, dict[str, str]] = {}
        for index in sorted(self._metadata_indexes, key=lambda m: m.offset):
            try:
                record = Metadata.read(
                    _stream(self._record(index.offset, index.length, Opcode.METADATA))
                )
            except (*_DAMAGE, OSError) as exc:
                self.damage.append(Damage(index.offset, f"metadata {index.name!r}", _why(exc)))
                continue
            out[record.name] = dict(record.metadata)
        return out

    # ------------------------------------------------------------------ the chunks
    def _chunk(self, index: ChunkIndex) -> list[Message]:
        """Every message of the chunk ``index`` points at; raises if it is damaged."""
        body = self._record(index.chunk_start_offset, index.chunk_length, Opcode.CHUNK)
        data = _decompress(Chunk.read(_stream(body)))
        messages, at, end = [], 0, len(data)
        while at < end:
            opcode, length = _RECORD.unpack_from(data, at)
            at += 9
            if length > end - at:
                raise ValueError("a record runs past the end of its chunk")
            if opcode == Opcode.MESSAGE:
                if length < _MESSAGE.size:
                    raise ValueError("a message record too short for its header")
                cid, sequence, log_time, publish_time = _MESSAGE.unpack_from(data, at)
                messages.append(
                    Message(
                        channel_id=cid,
                        sequence=sequence,
                        log_time=log_time,
                        publish_time=publish_time,
                        data=data[at + _MESSAGE.size : at + length],
                    )
                )
            elif opcode not in (Opcode.SCHEMA, Opcode.CHANNEL):  # both known from the summary
                raise ValueError(f"unexpected record (opcode {opcode:#x}) in a chunk")
            at += length
        return messages

    def messages(self, topics: Collection[str] | None = None) -> Iterator[tuple[Channel, Message]]:
        """(channel, message) of every message of ``topics`` (all when None) in the intact
        chunks, in file order (the order a trace's messages were written, by log time). A
        damaged chunk is skipped and added to :attr:`damage`, once however often it is read."""
        wanted = {cid for cid, ch in self.channels.items() if topics is None or ch.topic in topics}
        damaged = {d.offset for d in self.damage}
        for index in self.chunk_indexes:
            offset = index.chunk_start_offset
            if offset in damaged:
                continue
            try:
                messages = self._chunk(index)
            except Exception as exc:  # noqa: BLE001 - any failure of a chunk's checks is damage
                damaged.add(offset)
                self.damage.append(
                    Damage(
                        offset,
                        "chunk",
                        _why(exc),
                        index.message_start_time,
                        index.message_end_time,
                    )
                )
                continue
            if offset not in self._counted:
                self._counted.add(offset)
                self.read_counts.update(m.channel_id for m in messages)
            for message in messages:
                if message.channel_id in wanted:
                    yield self.channels[message.channel_id], message

    # ------------------------------------------------------------------ what was lost
    @property
    def t0_ns(self) -> int:
        """The run's start: what a chunk's time span is counted from."""
        return run_start_ns(self.metadata.get("minisim", {}), self.statistics.message_start_time)

    @property
    def unread(self) -> int:
        """Messages the statistics count and :meth:`messages` could not read (so far)."""
        return max(0, self.statistics.message_count - sum(self.read_counts.values()))

    def warning(self) -> str:
        """One line on what could not be read, or "" when nothing was damaged."""
        if not self.damage:
            return ""
        parts = [d.describe(self.t0_ns) for d in self.damage[:_NAMED]]
        if len(self.damage) > _NAMED:
            parts.append(f"and {len(self.damage) - _NAMED} more damaged records")
        text = f"{self.path}: " + "; ".join(parts)
        if self.unread:
            text += f"; {self.unread} of {self.statistics.message_count} messages unread"
        first = min(d.offset for d in self.damage)
        if any(i.chunk_start_offset < first for i in self.chunk_indexes):
            # recover keeps the records before the first damaged one (and nothing after it)
            text += (
                f"; `minisim recover {self.path}` copies the trace up to byte {first} into a clean"
                " file"
            )
        return text
