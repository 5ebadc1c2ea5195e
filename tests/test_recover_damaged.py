"""``minisim recover`` on damaged ``.part`` files (issue 14 item 7): cut at any byte or with
corrupted bytes, it keeps every intact record before the first damaged one and writes a valid
``.mcap``, or refuses with one message; never a traceback, never a stray ``.tmp``."""

from __future__ import annotations

import io
import struct
from pathlib import Path

import pytest
from conftest import run_minisim
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk, Message
from mcap.stream_reader import ReadDataStream, breakup_chunk

from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.trace.recover import RecoverError, recover
from minisim.trace.writer import TraceWriter

ROOT = Path(__file__).resolve().parent.parent
LOCKDOWN = ROOT / "scenarios" / "lockdown-house.toml"


@pytest.fixture(scope="module")
def trace(tmp_path_factory):
    """A finished 8-hour trace flushed every 30 min (16 small chunks), and its top-level records:
    ``(offset, end, opcode, messages in it)``."""
    path = tmp_path_factory.mktemp("damaged") / "day.mcap"
    scenario = load_scenario(LOCKDOWN, {"duration": "8h", "trace.flush_every": "30m"})
    with TraceWriter(path, scenario, seed=0, mode="shared") as writer:
        simulation.run(scenario, 0, mode="shared", subscribers=[writer])
    data = path.read_bytes()
    records, at = [], 8
    while at < len(data) - 8:
        opcode, length = struct.unpack_from("<BQ", data, at)
        end = at + 9 + length
        count = 0
        if opcode == Opcode.CHUNK:
            chunk = Chunk.read(ReadDataStream(io.BytesIO(data[at + 9 : end])))
            count = sum(isinstance(r, Message) for r in breakup_chunk(chunk, validate_crc=True))
        records.append((at, end, opcode, count))
        if opcode == Opcode.DATA_END:
            break
        at = end
    chunks = [r for r in records if r[2] == Opcode.CHUNK]
    assert len(chunks) >= 8
    return data, records


def _messages(path: Path) -> tuple[list[tuple[str, int, bytes]], object]:
    """(topic, log time, data) of every message in file order, and the summary."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        out = [
            (ch.topic, m.log_time, m.data)
            for _, ch, m in reader.iter_messages(log_time_order=False)
        ]
    return out, summary


def _check(part: Path, expected: int | None, original: list) -> int:
    """Recover ``part``; the result is complete and readable, or a RecoverError. Returns saved."""
    out = part.with_name(part.name + ".out.mcap")
    try:
        result = recover(part, out)
    except RecoverError as exc:
        assert "Traceback" not in str(exc) and str(exc).startswith(str(part))
        assert not out.exists()
        saved = 0
    else:
        path, saved = result
        assert path == out and saved > 0
        messages, summary = _messages(out)
        assert summary.statistics.message_count == saved == len(messages)
        # The intact start of the run, unchanged (same topics, times and bytes).
        assert messages == original[:saved]
        out.unlink()
    assert not list(part.parent.glob("*.tmp"))
    if expected is not None:
        assert saved == expected, (part.name, saved, expected)
    return saved


def _original(trace, tmp_path) -> list:
    data, _ = trace
    whole = tmp_path / "whole.mcap"
    whole.write_bytes(data)
    messages, _ = _messages(whole)
    return messages


def _saved_before(records, offset: int) -> int:
    """Messages of the chunks that end at or before ``offset`` (those a cut there leaves)."""
    return sum(count for _, end, _, count in records if end <= offset)


@pytest.mark.slow
def test_a_part_cut_anywhere_recovers_the_chunks_before_the_cut(trace, tmp_path):
    data, records = trace
    original = _original(trace, tmp_path)
    data_end = next(at for at, _, op, _ in records if op == Opcode.DATA_END)
    # 40 cuts spread over the file, plus some in the header, just after and inside chunks.
    cuts = {round(i * data_end / 40) for i in range(40)}
    cuts |= {0, 3, 8, 12, 20, 30, 37, 38}
    for at, end, opcode, _ in records[:12]:
        if opcode == Opcode.CHUNK:
            cuts |= {at, at + 5, at + 9, at + 40, (at + end) // 2, end - 1, end}
    first_chunk_end = next(end for _, end, op, _ in records if op == Opcode.CHUNK)
    for cut in sorted(cuts):
        part = tmp_path / f"cut{cut}.mcap.part"
        part.write_bytes(data[:cut])
        saved = _check(part, _saved_before(records, cut), original)
        if cut >= first_chunk_end:
            assert saved > 0
        part.unlink()


@pytest.mark.slow
def test_corrupted_bytes_inside_a_chunk_keep_the_chunks_before_it(trace, tmp_path):
    data, records = trace
    original = _original(trace, tmp_path)
    chunks = [(at, end) for at, end, op, _ in records if op == Opcode.CHUNK]
    for n, (at, end) in enumerate(chunks[:6]):
        for where in (0.3, 0.5, 0.9):  # inside the compressed records
            spot = at + int((end - at) * where)
            damaged = bytearray(data)
            for k in range(3):
                damaged[spot + k] ^= 0x5A
            part = tmp_path / f"flip{n}-{where}.mcap.part"
            part.write_bytes(bytes(damaged[: len(data) * 2 // 3]))
            _check(part, _saved_before(records, at), original)
            part.unlink()


@pytest.mark.slow
def test_corrupted_framing_is_either_recovered_or_refused(trace, tmp_path):
    data, records = trace
    original = _original(trace, tmp_path)
    # Every byte of a chunk's record header and fields, the metadata and the attachment.
    spots = [s for at, _, op, _ in records[1:5] for s in range(at, at + 60, 3)]
    spots += list(range(0, 40))
    fourth_chunk_end = [end for _, end, op, _ in records if op == Opcode.CHUNK][3]
    for spot in spots:
        damaged = bytearray(data[:fourth_chunk_end])
        damaged[spot] ^= 0xFF
        part = tmp_path / f"frame{spot}.mcap.part"
        part.write_bytes(bytes(damaged))
        _check(part, None, original)
        part.unlink()


@pytest.mark.slow
def test_the_cli_says_what_was_lost_and_refuses_what_cannot_be_saved(trace, tmp_path):
    data, records = trace
    chunks = [(at, end) for at, end, op, _ in records if op == Opcode.CHUNK]
    part = tmp_path / "torn.mcap.part"
    part.write_bytes(data[: (chunks[3][0] + chunks[3][1]) // 2])
    p = run_minisim("recover", part, cwd=tmp_path)
    assert p.returncode == 0, p.stderr
    saved = int(p.stdout.split("recovered ")[1].split()[0])
    assert saved == _saved_before(records, chunks[3][0]) > 0
    assert (tmp_path / "torn.mcap").is_file() and not list(tmp_path.glob("*.tmp"))
    note = recover(part, tmp_path / "again.mcap").note
    assert f"at byte {chunks[3][0]}" in note and "lost" in note
    for name, content in (("text.part", b"not a trace at all\n"), ("head.part", data[:20])):
        bad = tmp_path / name
        bad.write_bytes(content)
        p = run_minisim("recover", bad, cwd=tmp_path)
        assert p.returncode == 2 and "Traceback" not in p.stderr, p.stderr
        assert str(bad) in p.stderr or name in p.stderr
        assert not list(tmp_path.glob("*.tmp"))
    whole = tmp_path / "whole.mcap"
    whole.write_bytes(data)
    result = recover(whole, tmp_path / "copy.mcap")
    assert result.note == "" and result.saved == sum(c for *_, c in records)
    # A finished trace given to recover: copied, and said to need no recovering; a torn one
    # is not said to be finished. A name without .mcap is refused before anything is read.
    p = run_minisim("recover", whole, cwd=tmp_path)
    assert p.returncode == 0 and "was a finished trace" in p.stdout, p.stderr
    assert (tmp_path / "whole.mcap.recovered.mcap").is_file()
    p = run_minisim("recover", part, "--out", tmp_path / "third.mcap", cwd=tmp_path)
    assert p.returncode == 0 and "finished trace" not in p.stdout, p.stderr
    # A killed run's .part whose writing process finished it (the pipe closed) is whole, and
    # still a .part that needed recovering: not called a finished trace.
    closed = tmp_path / "killed.mcap.part"
    closed.write_bytes(data)
    p = run_minisim("recover", closed, cwd=tmp_path)
    assert p.returncode == 0 and "finished trace" not in p.stdout, p.stderr
    assert (tmp_path / "killed.mcap").is_file()
    p = run_minisim("recover", part, "--out", tmp_path / "salvage.txt", cwd=tmp_path)
    assert p.returncode == 2 and "ends in .mcap" in p.stderr
    assert not (tmp_path / "salvage.txt").exists()


def test_the_recovered_trace_keeps_its_lanes(trace, tmp_path):
    """A recovered trace is written as a finished one is: every chunk holds one lane's topics
    (so a viewer's Overview reads only its own chunks), and the messages are the original's."""
    from minisim.trace.schemas import lane

    data, records = trace
    data_end = next(at for at, _, opcode, _ in records if opcode == Opcode.DATA_END)
    part = tmp_path / "cut.mcap.part"
    part.write_bytes(data[:data_end])  # every chunk, no summary: a run killed at its end
    out = tmp_path / "recovered.mcap"
    _, saved = recover(part, out)
    assert saved == sum(count for *_, count in records)
    with open(out, "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {cid: ch.topic for cid, ch in summary.channels.items()}
    lanes = [
        {lane(topics[cid]) for cid in index.message_index_offsets}
        for index in summary.chunk_indexes
    ]
    assert len(lanes) > 1 and all(len(one) == 1 for one in lanes)
    assert len({next(iter(one)) for one in lanes}) > 1  # several lanes, each in its own chunks
    messages, _ = _messages(out)
    assert messages == _original(trace, tmp_path)


def test_a_link_to_nothing_at_the_output_is_the_users_and_is_refused(trace, tmp_path):
    """A dangling link or a loop at --out was replaced by the recovered file."""
    data, _ = trace
    part = tmp_path / "day.mcap.part"
    part.write_bytes(data)
    dangling, loop = tmp_path / "dangling.mcap", tmp_path / "loop1.mcap"
    dangling.symlink_to(tmp_path / "nowhere.mcap")
    loop.symlink_to(tmp_path / "loop2.mcap")
    (tmp_path / "loop2.mcap").symlink_to(loop)
    for target in (dangling, loop):
        with pytest.raises(RecoverError, match="a broken link; choose another path"):
            recover(part, target)
        assert target.is_symlink()
