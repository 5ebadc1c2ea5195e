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
