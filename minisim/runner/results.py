"""Results files: one JSON object per line per finished task, flushed and fsynced as it is
written, so resuming skips the tasks already there and every task is recorded exactly once
(:mod:`minisim.runner.executor` runs the plans)."""

from __future__ import annotations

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
        rows.append(row)
    return rows, end


class ResultsFile:
    """``results.jsonl``, open for appending: one JSON object per line, on disk once written."""

    def __init__(self, path: Path, handle: Any, rows: list[dict[str, Any]], dropped: int) -> None:
        self.path, self._handle = path, handle
        #: Rows already there (resume), in file order, and how many bytes of a torn line were cut.
        self.rows, self.dropped = rows, dropped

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
        handle = open(path, "ab")  # noqa: SIM115 - held open for the whole sweep
        if fcntl is not None:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                raise ResultsError(f"{path} is being written by another sweep") from None
        size = handle.seek(0, os.SEEK_END)
        if size > end:
            handle.truncate(end)
        return cls(path, handle, rows, size - end)

    def append(self, row: Mapping[str, Any]) -> None:
        self._handle.write(json.dumps(row, ensure_ascii=False, default=str).encode() + b"\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
        self.rows.append(dict(row))  # a later plan on the same file skips it

    def close(self) -> None:
        self._handle.close()
