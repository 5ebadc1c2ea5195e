"""Salvage the ``.part`` file of a run that was killed (SIGKILL, power loss) before it finished.

The writer flushes whole chunks every ``[trace] flush_every`` of simulated time, so the file on
disk is a valid MCAP start followed by complete chunks and perhaps a torn one. A streaming reader
(no summary or footer needed) takes every record up to the first damaged one, and a fresh writer
turns them into a complete, indexed ``.mcap``.
"""

from __future__ import annotations

from pathlib import Path

from mcap.exceptions import McapError
from mcap.records import Attachment, Channel, Header, Message, Metadata, Schema
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from minisim.trace.writer import CHUNK_SIZE


class RecoverError(Exception):
    """The file cannot be salvaged (missing, not MCAP, or the output exists)."""


def default_output(part: Path) -> Path:
    """``x.mcap.part`` -> ``x.mcap``; anything else -> ``<name>.recovered.mcap``."""
    if part.name.endswith(".part"):
        return part.with_name(part.name[: -len(".part")])
    return part.with_name(part.name + ".recovered.mcap")


def recover(part: Path | str, out: Path | str | None = None) -> tuple[Path, int]:
    """Copy every intact record of ``part`` into a new MCAP file; return (path, messages saved).

    Never overwrites: an existing output is an error, so nothing the user has is lost.
    """
    part = Path(part)
    target = Path(out) if out is not None else default_output(part)
    if not part.is_file():
        raise RecoverError(f"{part}: no such file")
    if target.exists():
        raise RecoverError(f"{target}: already exists; choose another path with --out")
    tmp = target.with_name(target.name + ".tmp")
    saved = 0
    with part.open("rb") as src:
        reader = StreamReader(src, validate_crcs=True)
        records = reader.records
        try:
            header = next(records)
        except (McapError, EOFError, ValueError, OSError) as exc:
            raise RecoverError(f"{part}: not an MCAP file ({exc})") from None
        if not isinstance(header, Header):
            raise RecoverError(f"{part}: not an MCAP file (no header)")
        with tmp.open("wb") as dst:
            writer = Writer(dst, chunk_size=CHUNK_SIZE, compression=CompressionType.ZSTD)
            writer.start(profile=header.profile, library=header.library)
            schemas: dict[int, int] = {}
            channels: dict[int, int] = {}
            try:
                for record in records:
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
            except (McapError, EOFError, ValueError, OSError, KeyError):
                pass  # the torn end of the file: everything before it is kept
            writer.finish()
    tmp.replace(target)
    return target, saved
