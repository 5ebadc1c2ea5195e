"""An MCAP file written for speed: message records framed by hand, many at a time.

mcap-python's ``Writer.add_message`` builds a record object and writes it field by field (about
6 µs per message here, most of what the trace used to cost). A trace's messages arrive in
batches already in log-time order, so this writer frames a run of messages at once (numpy
headers) into the open chunk and keeps the chunk's message index as arrays. Finished chunks are
compressed (zstd) and written in the calling thread: a compressing thread would not overlap
anything (the writing process already has the core the simulation leaves), and it cost the
caller several ms at each hand-over of the GIL. The rarer records (header, schemas, channels,
metadata, attachments, indexes, summary) use ``mcap.records``, so the layout is the one
``mcap.writer.Writer`` writes: schemas and channels inside the chunk of their first message and
repeated in the summary, a message index per channel after each chunk, statistics,
chunk/attachment/metadata indexes and summary offsets.

Lanes: each channel belongs to a lane, and each lane fills chunks of its own, so a chunk holds
the messages of one lane only. A viewer that reads some topics skips every chunk whose message
index holds none of them (MCAP's indexed readers do): the hourly overview of a five-day trace
is a few hundred kB to read instead of the whole file. Chunks of different lanes overlap in
time; within a lane they follow each other, so a topic's messages are in log-time order in
the file. A lane's chunk holds the schema and channel records of its channels, before their
first message (a schema used in two lanes is repeated, as the format allows).
"""

from __future__ import annotations

import operator
import struct
import zlib
from typing import BinaryIO

import numpy as np
import zstandard
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

MAGIC = b"\x89MCAP0\r\n"
#: A message record's opcode, length, channel id, sequence, log time and publish time.
_MESSAGE = struct.Struct("<BQHIQQ")
_MESSAGE_OVERHEAD = _MESSAGE.size  # 31 bytes before the data
_HEADER = np.dtype(
    [
        ("opcode", "u1"),
        ("length", "<u8"),
        ("channel", "<u2"),
        ("sequence", "<u4"),
        ("log_time", "<u8"),
        ("publish_time", "<u8"),
    ]
)  # packed: the same 31 bytes as _MESSAGE
assert _HEADER.itemsize == _MESSAGE.size
_HEADER_BYTES = np.dtype(("V", _MESSAGE.size))  # one header as raw bytes
_INDEX_HEAD = struct.Struct("<BQHI")  # a message index's opcode, length, channel, array size
_ZSTD_LEVEL = 1  # level 3 (mcap-python's) costs the writer 2% more instructions for 1% fewer bytes
# A chunk's records are checked by the zstd frame's own checksum (XXH64 of the uncompressed
# bytes, which every zstd decoder verifies) instead of the chunk's CRC-32 (0: "not computed",
# as the MCAP spec allows). The same protection: zlib's CRC-32 of the same bytes cost the
# writing process 3% of its instructions; the checksum, computed inside zstd, too little to
# tell apart (callgrind).
_CHECKSUM = True


def _u64_bytes(pairs: list[np.ndarray]) -> bytes:
    """A channel's (log time, offset) pairs as a message index's little-endian u64 array."""
    return np.concatenate(pairs).astype("<u8").tobytes()


class _Lane:
    """A lane's chunk in progress: its records, size, message index and time span."""

    __slots__ = ("parts", "size", "index", "start", "end", "schemas")

    def __init__(self) -> None:
        self.schemas: set[int] = set()  # schema ids whose record this lane has written
        self.clear()

    def clear(self) -> None:
        self.parts: list[bytes] = []
        self.size = 0
        self.index: dict[int, list[np.ndarray]] = {}  # channel: (log ns, offset) pairs
        self.start = -1
        self.end = 0


class McapFile:
    """One MCAP file being written: :meth:`channel`, then :meth:`messages` in non-decreasing
    log time, :meth:`flush` to push everything written so far to disk, :meth:`finish`."""

    def __init__(
        self,
        file: BinaryIO,
        library: str,
        *,
        chunk_size: int,
        metadata: dict[str, dict[str, str]],
        attachments: list[tuple[int, str, str, bytes]],
    ) -> None:
        self._file = file
        self._chunk_size = chunk_size
        self._schemas: dict[tuple[str, bytes], Schema] = {}  # by name and text
        self._channels: list[Channel] = []
        self._counts: list[int] = []
        self._sequence = 0
        self._chunk_indexes: list[ChunkIndex] = []
        self._attachment_indexes: list[AttachmentIndex] = []
        self._metadata_indexes: list[MetadataIndex] = []
        self._lanes: dict[int, _Lane] = {}  # by lane number, in order of first use
        self._lane_of = np.zeros(1, dtype=np.int64)  # by channel id (0: no channel)
        out = RecordBuilder()
        Header(profile="", library=library).write(out)
        file.write(MAGIC + out.end())
        for name, data in metadata.items():
            Metadata(name=name, metadata=data).write(out)
            record = out.end()
            self._metadata_indexes.append(MetadataIndex(file.tell(), len(record), name))
            file.write(record)
        for log_ns, name, media_type, data in attachments:
            Attachment(
                create_time=log_ns, log_time=log_ns, name=name, media_type=media_type, data=data
            ).write(out)
            record = out.end()
            self._attachment_indexes.append(
                AttachmentIndex(
                    offset=file.tell(),
                    length=len(record),
                    create_time=log_ns,
                    log_time=log_ns,
                    data_size=len(data),
                    name=name,
                    media_type=media_type,
                )
            )
            file.write(record)
        self._compressor = zstandard.ZstdCompressor(level=_ZSTD_LEVEL, write_checksum=_CHECKSUM)

    # ------------------------------------------------------------------ the chunks in progress
    def _lane(self, lane: int) -> _Lane:
        known = self._lanes.get(lane)
        if known is None:
            known = self._lanes[lane] = _Lane()
        return known

    def channel(self, topic: str, schema_name: str, schema: bytes, lane: int = 0) -> int:
        """Register ``topic`` in ``lane`` (its schema the first time the lane sees it); its
        channel id."""
        out = RecordBuilder()
        chunk = self._lane(lane)
        known = self._schemas.get((schema_name, schema))
        if known is None:
            known = self._schemas[schema_name, schema] = Schema(
                id=len(self._schemas) + 1, name=schema_name, encoding="jsonschema", data=schema
            )
        if known.id not in chunk.schemas:
            chunk.schemas.add(known.id)
            known.write(out)
        cid = len(self._channels) + 1
        channel = Channel(
            id=cid, topic=topic, message_encoding="json", schema_id=known.id, metadata={}
        )
        channel.write(out)
        self._channels.append(channel)
        self._counts.append(0)
        self._lane_of = np.append(self._lane_of, lane)
        record = out.end()
        chunk.parts.append(record)
        chunk.size += len(record)
        return cid

    def messages(self, batch: list[tuple[int, int, bytes]]) -> None:
        """Append ``(log_ns, channel id, data)`` messages, in non-decreasing time; a message's
        sequence number is its place in the batches. Each message goes to its channel's lane,
        where a chunk ends after the message that takes it past ``chunk_size``. The headers
        and the index entries of a run of messages are computed together (numpy), not one
        message at a time."""
        n = len(batch)
        if not n:
            return
        ns, cids, datas = zip(*batch, strict=True)
        lens = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        ns_a = np.fromiter(ns, dtype=np.int64, count=n)  # fromiter: no type discovery
        cid_a = np.fromiter(cids, dtype=np.int64, count=n)
        seq = np.arange(self._sequence + 1, self._sequence + n + 1)
        self._sequence += n
        lanes = self._lane_of[cid_a]
        if lanes.min() == lanes.max():  # one lane: no need to split the batch
            self._lane_messages(self._lane(int(lanes[0])), ns_a, cid_a, lens, seq, datas)
            return
        for lane in np.unique(lanes).tolist():
            at = np.flatnonzero(lanes == lane)
            picked = operator.itemgetter(*at.tolist())(datas) if len(at) > 1 else (datas[at[0]],)
            self._lane_messages(self._lane(lane), ns_a[at], cid_a[at], lens[at], seq[at], picked)

    def _lane_messages(
        self,
        chunk: _Lane,
        ns: np.ndarray,
        cids: np.ndarray,
        lens: np.ndarray,
        seq: np.ndarray,
        datas: tuple[bytes, ...],
    ) -> None:
        """One lane's messages of a batch, chunk after chunk."""
        n = len(ns)
        total = _MESSAGE_OVERHEAD + lens
        i = 0
        while i < n:
            after = chunk.size + np.cumsum(total[i:])  # the chunk's size after each message
            over = np.flatnonzero(after > self._chunk_size)
            j = i + int(over[0]) + 1 if over.size else n
            self._append(chunk, ns[i:j], cids[i:j], lens[i:j], seq[i:j], after[: j - i], datas[i:j])
            if over.size:
                chunk.end = int(ns[j - 1])
                self._end_chunk(chunk)
            i = j
        if chunk.index:
            chunk.end = int(ns[-1])

    def _append(
        self,
        chunk: _Lane,
        ns: np.ndarray,
        cids: np.ndarray,
        lens: np.ndarray,
        seq: np.ndarray,
        after: np.ndarray,
        datas: tuple[bytes, ...],
    ) -> None:
        """Messages that all go into ``chunk``; ``after``: its size after each."""
        m = len(ns)
        if not chunk.index:
            chunk.start = int(ns[0])
        head = np.empty(m, dtype=_HEADER)
        head["opcode"] = Opcode.MESSAGE
        head["length"] = _MESSAGE_OVERHEAD - 9 + lens
        head["channel"] = cids
        head["sequence"] = seq
        head["log_time"] = ns
        head["publish_time"] = ns
        parts: list[bytes] = [b""] * (2 * m)
        # Each header as its own bytes, split in C: a void dtype keeps trailing NUL bytes (a
        # bytes dtype would strip them), a seventh of the time of slicing in Python.
        parts[::2] = head.view(_HEADER_BYTES).tolist()
        parts[1::2] = datas
        chunk.parts += parts
        offsets = after - (_MESSAGE_OVERHEAD + lens)  # where each message starts
        # The index entries grouped by channel with one stable sort (a channel's entries keep
        # their order), instead of a mask per channel.
        order = np.argsort(cids, kind="stable")
        grouped = cids[order]
        starts = np.flatnonzero(np.concatenate(([True], grouped[1:] != grouped[:-1])))
        bounds = np.append(starts, m).tolist()
        channels = grouped[starts].tolist()
        pairs = np.empty((m, 2), dtype=np.int64)
        pairs[:, 0], pairs[:, 1] = ns[order], offsets[order]
        index, counts = chunk.index, self._counts
        for k in np.argsort(order[starts], kind="stable").tolist():  # by first appearance
            cid, a, b = channels[k], bounds[k], bounds[k + 1]
            index.setdefault(cid, []).append(pairs[a:b])
            counts[cid - 1] += b - a
        chunk.size = int(after[-1])

    def _end_chunk(self, chunk: _Lane) -> None:
        """Compress and write ``chunk`` (if it holds messages) and start the lane's next."""
        if not chunk.index:
            return
        self._write_chunk(chunk.parts, chunk.index, chunk.start, chunk.end)
        chunk.clear()

    def flush(self) -> None:
        """End every lane's chunk in progress and push everything so far to the file."""
        for chunk in self._lanes.values():
            self._end_chunk(chunk)
        self._file.flush()

    def _write_chunk(
        self,
        parts: list[bytes],
        index: dict[int, list[int]],
        start_ns: int,
        end_ns: int,
    ) -> None:
        file = self._file
        data = b"".join(parts)
        compressed = self._compressor.compress(data)
        out = RecordBuilder()
        Chunk(
            compression="zstd",
            data=compressed,
            message_start_time=start_ns,
            message_end_time=end_ns,
            uncompressed_crc=0,  # the frame's checksum (_CHECKSUM)
            uncompressed_size=len(data),
        ).write(out)
        chunk = out.end()
        chunk_offset = file.tell()
        file.write(chunk)
        index_offset = chunk_offset + len(chunk)
        offsets = {}
        records = []
        position = index_offset
        for cid, entries in index.items():
            body = _u64_bytes(entries)
            record = _INDEX_HEAD.pack(Opcode.MESSAGE_INDEX, 6 + len(body), cid, len(body)) + body
            offsets[cid] = position
            position += len(record)
            records.append(record)
        file.write(b"".join(records))
        self._chunk_indexes.append(
            ChunkIndex(
                message_start_time=start_ns,
                message_end_time=end_ns,
                chunk_start_offset=chunk_offset,
                chunk_length=len(chunk),
                message_index_offsets=offsets,
                message_index_length=position - index_offset,
                compression="zstd",
                compressed_size=len(compressed),
                uncompressed_size=len(data),
            )
        )

    # ------------------------------------------------------------------ the end
    def finish(self) -> None:
        """Write the last chunks, the data end, the summary and the footer (not closing the
        file)."""
        for chunk in self._lanes.values():
            self._end_chunk(chunk)
        file = self._file
        out = RecordBuilder()
        DataEnd(data_section_crc=0).write(out)
        file.write(out.end())
        summary_start = file.tell()
        groups: list[tuple[int, bytes]] = []

        def group(opcode: int, records: list) -> None:
            for record in records:
                record.write(out)
            groups.append((opcode, out.end()))

        group(Opcode.SCHEMA, list(self._schemas.values()))
        group(Opcode.CHANNEL, self._channels)
        chunks = self._chunk_indexes
        group(
            Opcode.STATISTICS,
            [
                Statistics(
                    message_count=sum(self._counts),
                    schema_count=len(self._schemas),
                    channel_count=len(self._channels),
                    attachment_count=len(self._attachment_indexes),
                    metadata_count=len(self._metadata_indexes),
                    chunk_count=len(chunks),
                    message_start_time=chunks[0].message_start_time if chunks else 0,
                    message_end_time=max((c.message_end_time for c in chunks), default=0),
                    channel_message_counts={
                        cid: n for cid, n in enumerate(self._counts, start=1) if n
                    },
                )
            ],
        )
        group(Opcode.CHUNK_INDEX, chunks)
        group(Opcode.ATTACHMENT_INDEX, self._attachment_indexes)
        group(Opcode.METADATA_INDEX, self._metadata_indexes)
        position = summary_start
        offsets = []
        for opcode, data in groups:
            offsets.append(SummaryOffset(opcode, position, len(data)))
            position += len(data)
        summary_offset_start = position
        for offset in offsets:
            offset.write(out)
        summary = b"".join(data for _, data in groups) + out.end()
        crc = zlib.crc32(summary)
        crc = zlib.crc32(
            struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, summary_offset_start), crc
        )
        Footer(
            summary_start=summary_start, summary_offset_start=summary_offset_start, summary_crc=crc
        ).write(out)
        file.write(summary + out.end() + MAGIC)
