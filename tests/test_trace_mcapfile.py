"""McapFile, the hand-framed MCAP writer, read back with the mcap library: every message's
header, its data and the message indexes, for log times whose headers end in NUL bytes (a run
that starts in 1970) as well as for today's."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
import zstandard
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader

from minisim.trace.mcapfile import McapFile

_MESSAGE_AT = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log and publish time


def _messages(t0: int, n: int, channels: int, seed: int) -> list[tuple[int, int, bytes]]:
    """``n`` messages in non-decreasing time from ``t0`` over ``channels`` channels, in a
    random order of channels, with data of random lengths (empty ones too) full of NULs."""
    rng = np.random.default_rng(seed)
    times = t0 + np.cumsum(rng.integers(0, 3, size=n))
    cids = rng.integers(1, channels + 1, size=n)
    return [
        (int(t), int(c), bytes(rng.integers(0, 3, size=int(rng.integers(0, 40))).astype(np.uint8)))
        for t, c in zip(times, cids, strict=True)
    ]


@pytest.mark.parametrize("t0", [0, 1_585_699_200_000_000_000], ids=["1970", "2020"])
def test_every_message_and_index_entry_reads_back(t0):
    channels = 5
    batch = _messages(t0, 3_000, channels, seed=t0 % 97)
    out = io.BytesIO()
    mcap = McapFile(out, "test", chunk_size=4_096, metadata={}, attachments=[])
    for i in range(channels):
        assert mcap.channel(f"/topic{i + 1}", "Schema", b"{}") == i + 1
    # Several calls, of uneven sizes: headers and index entries are built a call at a time.
    for a, b in [(0, 1), (1, 700), (700, 701), (701, 3_000)]:
        mcap.messages(batch[a:b])
    mcap.finish()
    data = out.getvalue()

    read = [
        (channel.id, message.sequence, message.log_time, message.publish_time, message.data)
        for _, channel, message in make_reader(io.BytesIO(data)).iter_messages()
    ]
    assert read == [(c, k + 1, t, t, d) for k, (t, c, d) in enumerate(batch)]

    # Every message index entry points at that channel's message with that log time, inside
    # its chunk, and each channel's entries list its messages of the chunk in order.
    chunk = None
    chunks = 0
    indexed: dict[int, list[int]] = {}
    for record in StreamReader(io.BytesIO(data), emit_chunks=True).records:
        if isinstance(record, Chunk):
            chunk = zstandard.ZstdDecompressor().decompress(record.data)
            chunks += 1
        elif isinstance(record, MessageIndex):
            for log_time, offset in record.records:
                opcode, _, channel, sequence, at, _ = _MESSAGE_AT.unpack_from(chunk, offset)
                assert (opcode, channel, at) == (0x05, record.channel_id, log_time)
                indexed.setdefault(channel, []).append(sequence)
    assert chunks > 10
    for cid in range(1, channels + 1):
        assert indexed[cid] == [k + 1 for k, (_, c, _) in enumerate(batch) if c == cid]


def test_lanes_fill_chunks_of_their_own_and_read_back_in_time_order():
    """Channels in three lanes: every chunk holds one lane's messages, a reader asked for one
    lane's topic opens only that lane's chunks, a streaming reader meets each channel (and its
    schema) before its messages, and every message reads back, in log-time order."""
    channels, lane_of = 6, {1: 0, 2: 0, 3: 1, 4: 2, 5: 1, 6: 0}
    batch = _messages(1_585_699_200_000_000_000, 4_000, channels, seed=5)
    out = io.BytesIO()
    mcap = McapFile(out, "test", chunk_size=2_048, metadata={}, attachments=[])
    for cid in range(1, channels + 1):  # one schema shared by all lanes
        assert mcap.channel(f"/topic{cid}", "Schema", b"{}", lane=lane_of[cid]) == cid
    for a, b in [(0, 1), (1, 900), (900, 905), (905, 4_000)]:
        mcap.messages(batch[a:b])
        if a == 900:
            mcap.flush()  # every lane's chunk ends
    mcap.finish()
    data = out.getvalue()

    reader = make_reader(io.BytesIO(data))
    read = [(m.sequence, c.id, m.log_time, m.data) for _, c, m in reader.iter_messages()]
    assert [t for _, _, t, _ in read] == sorted(t for _, _, t, _ in read)
    assert sorted(read) == [(k + 1, c, t, d) for k, (t, c, d) in enumerate(batch)]

    summary = reader.get_summary()
    lanes_of_chunks = [
        {lane_of[cid] for cid in index.message_index_offsets} for index in summary.chunk_indexes
    ]
    assert all(len(lanes) == 1 for lanes in lanes_of_chunks)
    assert {lane for lanes in lanes_of_chunks for lane in lanes} == {0, 1, 2}
    lane_2 = [i for i, lanes in enumerate(lanes_of_chunks) if lanes == {2}]
    assert 0 < len(lane_2) < len(lanes_of_chunks) / 2
    # What an indexed reader opens for /topic4: its lane's chunks and no other.
    wanted = [
        i for i, index in enumerate(summary.chunk_indexes) if 4 in index.message_index_offsets
    ]
    assert wanted == lane_2

    seen_schema, seen_channels = False, set()
    for record in StreamReader(io.BytesIO(data)).records:
        name = type(record).__name__
        if name == "Schema":
            seen_schema = True
        elif name == "Channel":
            assert seen_schema
            seen_channels.add(record.id)
        elif name == "Message":
            assert record.channel_id in seen_channels
    assert seen_channels == set(range(1, channels + 1))
