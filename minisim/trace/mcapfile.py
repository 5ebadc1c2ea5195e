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
"""

from __future__ import annotations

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
        self._new_chunk()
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

    # ------------------------------------------------------------------ the chunk in progress
    def _new_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._size = 0
        self._index: dict[int, list[np.ndarray]] = {}  # channel: (log ns, offset) pairs
        self._chunk_start = -1
        self._chunk_end = 0

    def channel(self, topic: str, schema_name: str, schema: bytes) -> int:
        """Register ``topic`` (its schema the first time it is seen); its channel id."""
        out = RecordBuilder()
        known = self._schemas.get((schema_name, schema))
        if known is None:
            known = self._schemas[schema_name, schema] = Schema(
                id=len(self._schemas) + 1, name=schema_name, encoding="jsonschema", data=schema
            )
            known.write(out)
        cid = len(self._channels) + 1
        channel = Channel(
            id=cid, topic=topic, message_encoding="json", schema_id=known.id, metadata={}
        )
        channel.write(out)
        self._channels.append(channel)
        self._counts.append(0)
        record = out.end()
        self._parts.append(record)
        self._size += len(record)
        return cid

    def messages(self, batch: list[tuple[int, int, bytes]]) -> None:
        """Append ``(log_ns, channel id, data)`` messages, in non-decreasing time; a message's
        sequence number is its place in the file. A chunk ends after the message that takes
        it past ``chunk_size``. The headers and the index entries of a run of messages are
        computed together (numpy), not one message at a time."""
        n = len(batch)
        if not n:
            return
        ns, cids, datas = zip(*batch, strict=True)
        lens = np.fromiter(map(len, datas), dtype=np.int64, count=n)
        ns_a = np.fromiter(ns, dtype=np.int64, count=n)  # fromiter: no type discovery
        cid_a = np.fromiter(cids, dtype=np.int64, count=n)
        total = _MESSAGE_OVERHEAD + lens
        i = 0
        while i < n:
            after = self._size + np.cumsum(total[i:])  # the chunk's size after each message
            over = np.flatnonzero(after > self._chunk_size)
            j = i + int(over[0]) + 1 if over.size else n
            self._append(ns_a[i:j], cid_a[i:j], lens[i:j], after[: j - i], datas[i:j])
            if over.size:
                self._chunk_end = ns[j - 1]
                self._end_chunk()
            i = j
        if self._index:
            self._chunk_end = ns[-1]

    def _append(
        self,
        ns: np.ndarray,
        cids: np.ndarray,
        lens: np.ndarray,
        after: np.ndarray,
        datas: tuple[bytes, ...],
    ) -> None:
        """Messages that all go into the chunk in progress; ``after``: its size after each."""
        m = len(ns)
        if not self._index:
            self._chunk_start = int(ns[0])
        head = np.empty(m, dtype=_HEADER)
        head["opcode"] = Opcode.MESSAGE
        head["length"] = _MESSAGE_OVERHEAD - 9 + lens
        head["channel"] = cids
        head["sequence"] = np.arange(self._sequence + 1, self._sequence + m + 1)
        head["log_time"] = ns
        head["publish_time"] = ns
        parts: list[bytes] = [b""] * (2 * m)
        # Each header as its own bytes, split in C: a void dtype keeps trailing NUL bytes (a
        # bytes dtype would strip them), a seventh of the time of slicing in Python.
        parts[::2] = head.view(_HEADER_BYTES).tolist()
        parts[1::2] = datas
        self._parts += parts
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
        index, counts = self._index, self._counts
        for k in np.argsort(order[starts], kind="stable").tolist():  # by first appearance
            cid, a, b = channels[k], bounds[k], bounds[k + 1]
            index.setdefault(cid, []).append(pairs[a:b])
            counts[cid - 1] += b - a
        self._size = int(after[-1])
        self._sequence += m

    def _end_chunk(self) -> None:
        """Compress and write the chunk in progress (if it holds messages)."""
        if not self._index:
            return
        self._write_chunk(self._parts, self._index, self._chunk_start, self._chunk_end)
        self._new_chunk()

    def flush(self) -> None:
        """End the chunk in progress and push everything so far to the file."""
        self._end_chunk()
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
        """Write the last chunk, the data end, the summary and the footer (not closing the
        file)."""
        self._end_chunk()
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
