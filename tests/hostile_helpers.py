"""What the hostile-output tests (test_hostile_outputs.py, test_hostile_full_disk.py) read of a
command: its one line of error, never a traceback; the names a folder holds."""

from __future__ import annotations

from pathlib import Path


def _one_line(text: str) -> str:
    lines = [line for line in text.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in text, text
    return lines[0]


def _names(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}
