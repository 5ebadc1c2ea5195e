"""Salvage the ``.part`` file of a run that was killed (SIGKILL, power loss) before it finished.

The writer flushes whole chunks every ``[trace] flush_every`` of simulated time, so the file on
disk is a valid MCAP start followed by complete chunks and perhaps a torn one; a disk fault may
also have damaged some bytes. Records are read one by one, each bounded by what is left of the
file (a damaged length never makes the reader allocate or read past the end), every chunk's
CRC and every attachment's CRC is checked, and a chunk is taken whole or not at all. Everything
up to the first damaged or torn record is copied into a fresh, complete and indexed ``.mcap``;
what follows it is lost, and :attr:`Recovered.note` says so.
"""

from __future__ import annotations

import io
import os
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    Header,
    McapRecord,
    Message,
    Metadata,
    Schema,
)
from mcap.writer import CompressionType, Writer

from minisim.textfile import missing
from minisim.trace.core import CHUNK_SIZE
from minisim.trace.mcapfile import MAGIC, McapFile
from minisim.trace.schemas import lane

#: Records that carry nothing to copy (indexes and summary): skipped, their framing checked.
_SKIPPED = frozenset(
    {
        Opcode.MESSAGE_INDEX,
        Opcode.CHUNK_INDEX,
        Opcode.ATTACHMENT_INDEX,
        Opcode.METADATA_INDEX,
        Opcode.STATISTICS,
        Opcode.SUMMARY_OFFSET,
    }
)
#: Records that end the data section: the file was complete up to here.
_END = frozenset({Opcode.DATA_END, Opcode.FOOTER})
#: What a damaged record raises while being parsed (``UnicodeDecodeError`` is a ValueError).
_DAMAGE = (
    McapError,
    struct.error,
    ValueError,
    EOFError,
    KeyError,
    IndexError,
    MemoryError,
    OverflowError,
)


class RecoverError(Exception):
    """The file cannot be salvaged (missing, not MCAP, or the output exists)."""


class Recovered(tuple):
    """``(path, messages saved)``, unpacked as such, with ``note``: what was lost, if anything.

    ``note`` is one sentence such as "the file ends inside a record at byte 123456: the 789
    bytes from there on are lost", or "" when the file was complete.
    """

    note: str

    def __new__(cls, path: Path, saved: int, note: str = "") -> Recovered:
        self = super().__new__(cls, (path, saved))
        self.note = note
        return self

    @property
    def path(self) -> Path:
        return self[0]

    @property
    def saved(self) -> int:
        return self[1]


class _Damaged(Exception):
    """The record at ``offset`` is torn or damaged (``why``): nothing from it on is kept."""

    def __init__(self, offset: int, why: str) -> None:
        super().__init__(f"{why} at byte {offset}")
        self.offset, self.why = offset, why


def is_finished(path: Path) -> bool:
    """Whether ``path`` ends as a finished MCAP file does (its closing magic). A finished trace
    does; so may a killed run's ``.part``, which its writing process finishes with what it had
    received when the pipe closed."""
    try:
        with Path(path).open("rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < 2 * len(MAGIC):
                return False
            f.seek(size - len(MAGIC))
            return f.read(len(MAGIC)) == MAGIC
    except OSError:
        return False


def default_output(part: Path) -> Path:
    """``x.mcap.part`` -> ``x.mcap``; anything else -> ``<name>.recovered.mcap``."""
    if part.name.endswith(".part"):
        return part.with_name(part.name[: -len(".part")])
    return part.with_name(part.name + ".recovered.mcap")


def _stream(data: bytes) -> ReadDataStream:
    return ReadDataStream(io.BytesIO(data))


def _decompress(chunk: Chunk) -> bytes:
    """The chunk's records, checked against its size and CRC (zstd: its frame checksum); raises
    ValueError (zstandard.ZstdError) if damaged."""
    if chunk.compression == "zstd":
        import zstandard

        # Streamed in pieces: a damaged size field never makes it allocate more than the data
        # really holds (plus one piece).
        reader = zstandard.ZstdDecompressor().stream_reader(io.BytesIO(chunk.data))
        pieces, total = [], 0
        while total <= chunk.uncompressed_size:
            piece = reader.read(1 << 20)
            if not piece:
                break
            pieces.append(piece)
            total += len(piece)
        data = b"".join(pieces)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(chunk.data)
    elif chunk.compression == "":
        data = chunk.data
    else:
        raise ValueError(f"unknown compression {chunk.compression!r}")
    if len(data) != chunk.uncompressed_size:
        raise ValueError("chunk size does not match its records")
    if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


def _chunk_records(data: bytes) -> list[McapRecord]:
    """Every record inside a (CRC-checked) chunk, each bounded by its length."""
    out: list[McapRecord] = []
    at = 0
    while at < len(data):
        opcode, length = struct.unpack_from("<BQ", data, at)
        at += 9
        if length > len(data) - at:
            raise ValueError("record runs past the end of its chunk")
        body = data[at : at + length]
        at += length
        if opcode == Opcode.SCHEMA:
            out.append(Schema.read(_stream(body)))
        elif opcode == Opcode.CHANNEL:
            out.append(Channel.read(_stream(body)))
        elif opcode == Opcode.MESSAGE:
            out.append(Message.read(_stream(body), length))
        else:
            raise ValueError(f"unexpected record (opcode {opcode:#x}) in a chunk")
    return out


def _records(src: io.BufferedReader, size: int) -> Iterator[list[McapRecord]]:
    """Groups of intact records after the header (a chunk's records together), in file order.

    Raises :class:`_Damaged` at the first torn or damaged record; returns at the data end.
    """
    at = src.tell()
    while True:
        try:
            head = src.read(9)
        except OSError as exc:  # a bad sector: keep what came before it
            raise _Damaged(at, f"a read error ({exc.strerror or exc})") from None
        if not head:
            raise _Damaged(at, "the file ends without its summary (the run was cut off)")
        if len(head) < 9:
            raise _Damaged(at, "the file ends inside a record")
        opcode, length = struct.unpack("<BQ", head)
        if length > size - at - 9:
            raise _Damaged(at, "the file ends inside a record")
        if opcode in _END:
            return
        try:
            body = src.read(length)
        except OSError as exc:
            raise _Damaged(at, f"a read error ({exc.strerror or exc})") from None
        if len(body) != length:
            raise _Damaged(at, "the file ends inside a record")
        try:
            if opcode == Opcode.CHUNK:
                group = _chunk_records(_decompress(Chunk.read(_stream(body))))
            elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
                group = [(Schema if opcode == Opcode.SCHEMA else Channel).read(_stream(body))]
            elif opcode == Opcode.MESSAGE:
                group = [Message.read(_stream(body), length)]
            elif opcode == Opcode.METADATA:
                group = [Metadata.read(_stream(body))]
            elif opcode == Opcode.ATTACHMENT:
                if length < 4:
                    raise ValueError("attachment too short")
                (crc,) = struct.unpack_from("<I", body, length - 4)
                if crc != 0 and zlib.crc32(body[:-4]) != crc:
                    raise ValueError("attachment CRC mismatch")
                group = [Attachment.read(_stream(body))]
            elif opcode in _SKIPPED:
                group = []
            else:
                raise ValueError(f"unknown record (opcode {opcode:#x})")
        except _DAMAGE as exc:
            raise _Damaged(at, f"a damaged record ({exc})") from None
        except Exception as exc:  # zstandard.ZstdError, lz4's errors: damaged compressed data
            raise _Damaged(at, f"a damaged record ({type(exc).__name__}: {exc})") from None
        yield group
        at += 9 + length


def _header(src: io.BufferedReader, part: Path, size: int) -> Header:
    if size == 0:
        raise RecoverError(f"{part}: an empty file: nothing to recover")
    if src.read(len(MAGIC)) != MAGIC:
        raise RecoverError(f"{part}: not an MCAP file (it does not start with the MCAP magic)")
    head = src.read(9)
    if len(head) < 9:
        raise RecoverError(f"{part}: nothing to recover (the file ends inside its header)")
    opcode, length = struct.unpack("<BQ", head)
    if opcode != Opcode.HEADER or length > size - len(MAGIC) - 9:
        raise RecoverError(f"{part}: nothing to recover (its MCAP header is damaged)")
    body = src.read(length)
    try:
        return Header.read(_stream(body))
    except _DAMAGE:
        raise RecoverError(f"{part}: nothing to recover (its MCAP header is damaged)") from None


def _minisims_own(src: io.BufferedReader, size: int, header: Header) -> bool:
    """Whether the intact records are of the kind minisim's writer makes (JSON messages of
    JSON-schema channels, each schema before its channels, the metadata and attachments
    first, each metadata name once): then :func:`_copy_in_lanes` keeps the trace's lanes.
    Reads from where ``src`` is and leaves it there."""
    at = src.tell()
    schemas: set[int] = set()
    names: set[str] = set()
    started = False
    try:
        for group in _records(src, size):
            for record in group:
                if isinstance(record, Metadata | Attachment):
                    if started or (isinstance(record, Metadata) and record.name in names):
                        return False
                    if isinstance(record, Metadata):
                        names.add(record.name)
                elif isinstance(record, Schema):
                    started = True
                    if record.encoding != "jsonschema":
                        return False
                    schemas.add(record.id)
                elif isinstance(record, Channel):
                    started = True
                    if record.message_encoding != "json" or record.schema_id not in schemas:
                        return False
                elif isinstance(record, Message):
                    started = True
    except _Damaged:
        pass  # what comes before the damage is what is copied
    finally:
        src.seek(at)
    return header.profile == ""


def _copy_in_lanes(
    src: io.BufferedReader, size: int, header: Header, dst: io.BufferedWriter
) -> tuple[int, str]:
    """:func:`_copy` by minisim's own writer (:class:`~minisim.trace.mcapfile.McapFile`): each
    topic in its lane (:func:`minisim.trace.schemas.lane`), so a viewer of the recovered trace
    reads only the chunks of the topics it shows, as it does in a finished one. Each of the
    original's chunks becomes one chunk of the copy, so the messages keep their order in the
    file, their times and their data; their sequence numbers are their order in the copy."""
    metadata: dict[str, dict[str, str]] = {}
    attachments: list[tuple[int, str, str, bytes]] = []
    schemas: dict[int, Schema] = {}
    channels: dict[int, int] = {}
    writer: McapFile | None = None
    batch: list[tuple[int, int, bytes]] = []
    saved = skipped = 0
    note = ""

    def started() -> McapFile:
        nonlocal writer
        if writer is None:
            writer = McapFile(
                dst,
                header.library,
                chunk_size=CHUNK_SIZE,
                metadata=metadata,
                attachments=attachments,
            )
        return writer

    try:
        for group in _records(src, size):
            for record in group:
                if isinstance(record, Metadata):
                    metadata[record.name] = dict(record.metadata)
                elif isinstance(record, Attachment):
                    attachments.append(
                        (record.log_time, record.name, record.media_type, record.data)
                    )
                elif isinstance(record, Schema):
                    schemas.setdefault(record.id, record)
                elif isinstance(record, Channel):
                    if record.id not in channels:
                        schema = schemas[record.schema_id]
                        channels[record.id] = started().channel(
                            record.topic, schema.name, schema.data, lane(record.topic)
                        )
                elif isinstance(record, Message):
                    cid = channels.get(record.channel_id)
                    if cid is None:
                        skipped += 1
                        continue
                    batch.append((record.log_time, cid, record.data))
                    saved += 1
            if batch:  # the original's chunk ends here: so does the copy's
                started().messages(batch)
                batch = []
                started().flush()
    except _Damaged as damage:
        note = _lost(damage, size)
    out = started()
    out.messages(batch)
    if skipped:
        lost = f"{skipped} messages of channels never declared were dropped"
        note = f"{note}; {lost}" if note else lost
    out.finish()
    return saved, note


def _lost(damage: _Damaged, size: int) -> str:
    rest = size - damage.offset
    lost = f"the {rest} bytes from there on are lost" if rest else "anything after is lost"
    return f"{damage.why} at byte {damage.offset}: {lost}"


def _copy(
    src: io.BufferedReader, size: int, header: Header, dst: io.BufferedWriter
) -> tuple[int, str]:
    """Write every intact record to ``dst``; return (messages saved, what was lost or "")."""
    if _minisims_own(src, size, header):
        return _copy_in_lanes(src, size, header, dst)
    writer = Writer(dst, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
    writer.start(profile=header.profile, library=header.library)
    schemas: dict[int, int] = {}
    channels: dict[int, int] = {}
    saved = skipped = 0
    note = ""
    try:
        for group in _records(src, size):
            for record in group:
                if isinstance(record, Schema):
                    if record.id not in schemas:
                        schemas[record.id] = writer.register_schema(
                            record.name, record.encoding, record.data
                        )
                elif isinstance(record, Channel):
                    if record.id not in channels:
                        channels[record.id] = writer.register_channel(
                            record.topic,
                            record.message_encoding,
                            schemas.get(record.schema_id, 0),
                            dict(record.metadata),
                        )
                elif isinstance(record, Message):
                    if record.channel_id in channels:
                        writer.add_message(
                            channels[record.channel_id],
                            record.log_time,
                            record.data,
                            record.publish_time,
                            record.sequence,
                        )
                        saved += 1
                    else:
                        skipped += 1
                elif isinstance(record, Metadata):
                    writer.add_metadata(record.name, dict(record.metadata))
                elif isinstance(record, Attachment):
                    writer.add_attachment(
                        record.create_time,
                        record.log_time,
                        record.name,
                        record.media_type,
                        record.data,
                    )
    except _Damaged as damage:
        note = _lost(damage, size)
    if skipped:
        lost = f"{skipped} messages of channels never declared were dropped"
        note = f"{note}; {lost}" if note else lost
    writer.finish()
    return saved, note


def recover(part: Path | str, out: Path | str | None = None) -> Recovered:
    """Copy every intact record of ``part`` into a new MCAP file.

    Returns ``(path, messages saved)`` (a :class:`Recovered`, whose ``note`` says what was
    lost). Never overwrites: an existing output is an error, so nothing the user has is lost.
    Raises :class:`RecoverError` when nothing can be salvaged (not MCAP, its header damaged, no
    message intact) or the output cannot be written; no ``.tmp`` file is left behind.
    """
    part = Path(part)
    target = Path(out) if out is not None else default_output(part)
    if not part.is_file():
        what = "not a regular file (a folder or a device)" if part.exists() else missing(part)
        raise RecoverError(f"{part}: {what}: expected the .part trace a killed run left")
    if target.exists():
        raise RecoverError(f"{target}: already exists; choose another path with --out")
    if target.is_symlink():  # a link to nothing (or a loop): a file of the user's all the same
        raise RecoverError(f"{target}: a broken link; choose another path with --out")
    tmp = target.with_name(target.name + ".tmp")
    writing = False
    try:
        with part.open("rb") as src:
            size = os.fstat(src.fileno()).st_size
            header = _header(src, part, size)
            writing = True  # from here on an OSError is the output's (reads are damage)
            try:
                with tmp.open("wb") as dst:
                    saved, note = _copy(src, size, header, dst)
                if saved == 0:
                    raise RecoverError(
                        f"{part}: nothing to recover: no message is intact"
                        + (f" ({note})" if note else "")
                    )
                tmp.replace(target)
            except BaseException:
                tmp.unlink(missing_ok=True)
                raise
    except OSError as exc:
        where, doing = (target, "cannot write") if writing else (part, "cannot read")
        raise RecoverError(f"{where}: {doing} ({exc.strerror or exc})") from None
    return Recovered(target, saved, note)
