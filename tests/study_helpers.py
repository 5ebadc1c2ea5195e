"""A study small enough for the study tests (test_study*.py): one world, two cells, two
learners, two households, two hours."""

from __future__ import annotations

from pathlib import Path

from conftest import LOCKDOWN


def tiny_text(**changes: str) -> str:
    """A study small enough for a test: one world, two cells, two learners, two hours."""
    keys = {
        "name": '"tiny"',
        "learners": '["q_learning", "dyna_q_plus"]',
        "reference": '"q_learning"',
        "seeds": "2",
        "households": "2",
        "duration": '"2h"',
        "checkpoints": '"1h"',
    }
    keys.update(changes)
    head = "".join(f"{k} = {v}\n" for k, v in keys.items() if v is not None)
    return (
        head
        + f'[[world]]\nname = "literal"\nscenario = "{LOCKDOWN.as_posix()}"\n'
        + '[grid]\n"perception.user.miss_rate" = [0, 0.3]\n'
    )


def write_study(tmp_path: Path, **changes: str) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(tiny_text(**changes))
    return path
