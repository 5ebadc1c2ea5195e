"""Overrides: dotted key paths (``perception.user.miss_rate``, ``person[0].jitter``) set on a
scenario's raw TOML before it is checked, as if written in the file.

They come from sweep files (``[set]``, ``[grid]``), the CLI's ``--duration`` and the Gymnasium
env. An error an override causes names it (`` (from override PATH = VALUE)``).
"""

from __future__ import annotations

import copy
import re
import typing

from minisim.scenario.checker import Checker, join
from minisim.scenario.errors import Issue

__all__ = ["apply_overrides", "path_tokens", "set_path"]

_SEGMENT = re.compile(r"([^.\[\]]+)((?:\[\d+\])*)")
_PATH_HELP = 'expected a dotted key path such as "perception.user.miss_rate" or "person[0].jitter"'


def path_tokens(path: str) -> list[str | int]:
    """``"person[0].jitter"`` -> ``["person", 0, "jitter"]``; ``ValueError`` if malformed."""
    tokens: list[str | int] = []
    for part in path.split("."):
        match = _SEGMENT.fullmatch(part)
        if match is None:
            raise ValueError(_PATH_HELP)
        tokens.append(match.group(1))
        tokens.extend(int(i) for i in re.findall(r"\[(\d+)\]", match.group(2)))
    return tokens


def set_path(raw: dict[str, object], path: str, value: object) -> None:
    """Set ``value`` at ``path`` in ``raw``, creating missing tables (not array entries)."""
    tokens = path_tokens(path)
    node: typing.Any = raw
    shown = ""
    for token, following in zip(tokens, [*tokens[1:], None], strict=True):
        if isinstance(token, int):
            if not isinstance(node, list) or not 0 <= token < len(node):
                size = len(node) if isinstance(node, list) else 0
                raise ValueError(f"{shown} has {size} entries, no [{token}]")
            shown += f"[{token}]"
        else:
            if not isinstance(node, dict):
                raise ValueError(f"{shown} is not a table, so it has no key {token}")
            if following is not None and token not in node:
                node[token] = [] if isinstance(following, int) else {}
            shown = join(shown, token)
        if following is None:
            node[token] = copy.deepcopy(value)
        else:
            node = node[token]


def apply_overrides(ck: Checker, raw: dict[str, object]) -> None:
    """Set ``ck.overrides`` on ``raw``; one that cannot be set is an issue naming it."""
    for path, value in ck.overrides.items():
        note = ck.note(path, value)
        try:
            set_path(raw, path, value)
        except ValueError as err:
            message = f"cannot apply this override: {err}{note}"
            ck.issues.append(Issue(ck.source, path, message, override=path, note=note))
