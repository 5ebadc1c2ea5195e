"""How minisim recognises the files it wrote: an output may be replaced without ``--force`` only
if it is minisim's own of the same kind (:func:`minisim.runner.outputs.check_output`). Each
kind has a test that reads the file's first bytes, never the whole of a large one."""

from __future__ import annotations

import json
import struct
from pathlib import Path

MCAP_MAGIC = b"\x89MCAP0\r\n"
_HEADER_OPCODE = 0x01

#: The kinds of output minisim writes, for the checks and the messages.
TRACE, SUMMARY = "trace", "summary"


def _is_minisim_trace(path: Path) -> bool:
    """Whether ``path`` starts as an MCAP file whose header names minisim as its library."""
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    if not head.startswith(MCAP_MAGIC) or len(head) < len(MCAP_MAGIC) + 9:
        return False
    at = len(MCAP_MAGIC)
    if head[at] != _HEADER_OPCODE:
        return False
    try:
        at += 9
        (n,) = struct.unpack_from("<I", head, at)
        at += 4 + n  # profile
        (n,) = struct.unpack_from("<I", head, at)
        library = head[at + 4 : at + 4 + n].decode("utf-8", "replace")
    except struct.error:
        return False
    return library.startswith("minisim")


PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def _is_minisim_png(path: Path) -> bool:
    """Whether ``path`` is a PNG whose ``Software`` text chunk (before the image data, where
    :func:`minisim.report.run_plot.save` puts it) names minisim."""
    try:
        with path.open("rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    return head.startswith(PNG_MAGIC) and b"tEXtSoftware\x00minisim" in head


def _json(path: Path) -> object:
    """The JSON value in ``path``, or None when it holds none."""
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, UnicodeDecodeError):
        return None


def _json_with(keys: set[str]):
    """A test for a JSON object holding ``keys`` (how minisim recognises its own JSON files)."""

    def test(path: Path) -> bool:
        data = _json(path)
        return isinstance(data, dict) and keys <= data.keys()

    return test


def _json_list_of(keys: set[str]):
    """A test for a JSON array of objects each holding ``keys``."""

    def test(path: Path) -> bool:
        data = _json(path)
        return (
            isinstance(data, list)
            and bool(data)
            and all(isinstance(x, dict) and keys <= x.keys() for x in data)
        )

    return test


EVALUATION, ORACLE = "evaluation", "oracle"
#: A sweep's ``robustness.json`` (the numbers of its figures).
SWEEP_NUMBERS = "sweep's figure numbers"
CALIBRATION, CALIBRATED = "calibration", "calibrated scenario"
_OWN = {
    TRACE: _is_minisim_trace,
    SUMMARY: _json_with({"scenario", "seed", "mode", "learners"}),
    EVALUATION: _json_with({"scenario", "definition", "policies"}),
    ORACLE: _json_with({"scenario", "objective", "policy", "restarts"}),
    CALIBRATION: _json_with({"name", "parameters", "targets", "points", "validation"}),
    CALIBRATED: lambda path: _starts_with(path, CALIBRATED_MARK),
    SWEEP_NUMBERS: _json_list_of({"parameter", "curves"}),
}

#: The first line of a calibrated scenario minisim wrote (how it recognises its own).
CALIBRATED_MARK = "# Written by `minisim calibrate`"


def _starts_with(path: Path, mark: str) -> bool:
    try:
        with path.open("rb") as f:
            return f.read(len(mark.encode())) == mark.encode()
    except OSError:
        return False


#: A plot of ``minisim plot`` or ``run --plot`` (:func:`_is_minisim_png` recognises its own).
PLOT = "plot"
_OWN[PLOT] = _is_minisim_png


def is_own(kind: str, path: Path) -> bool:
    """Whether ``path`` is an output of ``kind`` that minisim wrote."""
    return _OWN[kind](path)
