"""Results files: one JSON object per line per finished task, written whole (one ``write`` of
the full line) and fsynced as it is written, so resuming skips the tasks already there and every
task is recorded exactly once (:mod:`minisim.runner.executor` runs the plans).

A row that cannot be written (a full disk, an I/O error) is cut off again and raised as
:class:`ResultsWriteError`: the file keeps every complete row and nothing else. A half-written
last line left by a crash is not a row: reading ignores it, and :meth:`ResultsFile.open` cuts it
off before appending (and says how many bytes it dropped).
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

try:  # POSIX: one command at a time writes a results file
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


#: Row fields that name a run, quoted when a results file holds runs a plan does not plan.
_NAMING = ("cell", "overrides", "seed_index", "seed", "reading")


class ResultsError(Exception):
    """A results file that cannot be written or continued (a usage error: exit status 2)."""


class ResultsWriteError(OSError):
    """A row that could not be appended (a full disk, an I/O error): an ``OSError`` naming the
    results file, which holds its ``kept`` complete rows and nothing of the failed one."""

    #: how many complete rows the file holds
    kept = 0

    @classmethod
    def of(cls, cause: OSError, path: Path, kept: int) -> ResultsWriteError:
        exc = cls(cause.errno, cause.strerror or str(cause), str(path))
        exc.kept = kept
        return exc

    def message(self, advice: str = "rerun with --resume to continue from them") -> str:
        """One line: the file, the error, what is kept, and ``advice``."""
        rows = "row is" if self.kept == 1 else "rows are"
        return (
            f"{self.filename}: cannot append a row: {self.strerror}; its {self.kept} complete "
            f"{rows} kept: {advice}"
        )


def read_rows(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The rows of a results file and the byte length of its complete lines (a crash can leave
    a last line half written: it is not a row, and resuming cuts it off)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    rows = []
    for number, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict) or not isinstance(row.get("run"), str):
            raise ResultsError(
                f"{path}:{number}: not a row of a minisim results file (a JSON object with "
                "'run'): choose another --out"
            )
        if row.get("status") not in ("ok", "error") or not isinstance(row.get("summary", {}), dict):
            raise ResultsError(
                f"{path}:{number}: not a row as minisim writes it ('status' \"ok\" or "
                "\"error\", a 'summary' object): was it edited? Choose another --out"
            )
        rows.append(row)
    return rows, end


class ResultsFile:
    """``results.jsonl``, open for appending: one JSON object per line, on disk once written."""

    def __init__(
        self, path: Path, handle: Any, rows: list[dict[str, Any]], dropped: int, end: int
    ) -> None:
        self.path, self._handle = path, handle
        #: Rows already there (resume), in file order, and how many bytes of a torn line were cut.
        self.rows, self.dropped = rows, dropped
        self._end = end  # the byte length of the complete rows

    @staticmethod
    def check(path: Path, planned: Iterable[str] | None, *, resume: bool) -> tuple[list[dict], int]:
        """The rows to keep (see :func:`read_rows`), or :class:`ResultsError` if ``path`` holds
        results and ``resume`` is not set, or holds runs this plan does not plan (``planned``
        None: a search whose plan grows as it goes, any row is kept). Writes nothing.
        """
        if path.exists() and path.stat().st_size > 0 and not resume:
            raise ResultsError(
                f"{path} already holds results: pass --resume to continue it, or choose "
                "another --out"
            )
        rows, end = read_rows(path) if resume and path.exists() else ([], 0)
        seen: set[str] = set()
        for row in rows:
            if row["run"] in seen:
                raise ResultsError(
                    f"{path}: the run {row['run']} is there twice; a results file holds every "
                    "run once (was it edited, or two files joined?): choose another --out"
                )
            seen.add(row["run"])
        if planned is None:
            return rows, end
        planned = set(planned)
        unknown = [r for r in rows if r["run"] not in planned]
        if unknown:
            first = {k: v for k, v in unknown[0].items() if k in _NAMING}
            raise ResultsError(
                f"{path} holds {len(unknown)} runs that this command does not plan (first: "
                f"{json.dumps(first, default=str)}): the scenario, an override, a reading, the "
                "number of seeds or the sweep file changed since; choose another --out"
            )
        return rows, end

    @classmethod
    def open(cls, path: Path, planned: Iterable[str] | None, *, resume: bool) -> ResultsFile:
        """Create ``path`` or, with ``resume``, continue it (after :meth:`check`); a torn last
        line is cut off. Only one sweep at a time may hold a results file."""
        rows, end = cls.check(path, planned, resume=resume)
        path.parent.mkdir(parents=True, exist_ok=True)
        # Unbuffered: each row is one write() of its whole line (:func:`_write_line`).
        handle = open(path, "ab", buffering=0)  # noqa: SIM115 - held open for the whole plan
        if fcntl is not None:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                raise ResultsError(
                    f"{path}: another minisim run is writing it; wait for it to end, or choose "
                    "another --out"
                ) from None
        size = handle.seek(0, os.SEEK_END)
        if size > end:
            handle.truncate(end)
        return cls(path, handle, rows, size - end, end)

    def append(self, row: Mapping[str, Any]) -> None:
        """Write ``row`` as one line, on disk when this returns; or raise
        :class:`ResultsWriteError` with the file as it was (the failed line cut off again)."""
        line = json.dumps(row, ensure_ascii=False, default=str).encode() + b"\n"
        try:
            _write_line(self._handle, line)
            os.fsync(self._handle.fileno())
        except OSError as exc:
            with contextlib.suppress(OSError):  # freeing space: it works on a full disk too
                os.ftruncate(self._handle.fileno(), self._end)
            raise ResultsWriteError.of(exc, self.path, len(self.rows)) from exc
        self._end += len(line)
        self.rows.append(dict(row))  # a later plan on the same file skips it

    def close(self) -> None:
        self._handle.close()


def _write_line(handle: Any, line: bytes) -> None:
    """Append ``line`` to the unbuffered ``handle``: one ``write`` of the whole line (a short
    write, which only a disk filling up mid-line gives a regular file, is finished or fails)."""
    view = memoryview(line)
    while view:
        view = view[handle.write(view) :]
