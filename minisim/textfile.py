"""Reading a small text file a user names (a scenario, a study, a policy), with limits: a FIFO
would block, ``/dev/zero`` never end and a huge file fill memory, so only a regular file of at
most a megabyte is read. A leaf module: every floor may use it."""

from __future__ import annotations

import os
import stat
from pathlib import Path

#: The largest input file read (no scenario, study, sweep, calibration or policy needs 1 %).
MAX_BYTES = 1 << 20


class TextFileError(Exception):
    """Why a file could not be read, in words (``str(err)``: "not a regular file", ...)."""


def missing(path: str | Path) -> str:
    """Why a path that does not exist is not there, in words: a link to nothing (or to itself,
    a loop) is not a missing file to the user who made it."""
    return "a broken link (to nothing, or a loop)" if Path(path).is_symlink() else "no such file"


def read_text(path: str | Path, limit: int = MAX_BYTES) -> str:
    """The UTF-8 text of the regular file at ``path``, at most ``limit`` bytes; a byte-order
    mark is kept (the TOML reader skips it). Raises :class:`TextFileError`."""
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):
            raise TextFileError("not a regular file")
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as err:
        raise TextFileError(err.strerror or str(err)) from None
    if len(data) > limit:
        raise TextFileError(f"over {limit >> 20} MB" if limit >= 1 << 20 else f"over {limit} bytes")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        raise TextFileError("not UTF-8 text") from None
