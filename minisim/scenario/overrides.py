"""Overrides: dotted key paths (``perception.user.miss_rate``, ``person[0].jitter``) set on a
scenario's raw TOML before it is checked, as if written in the file.

They come from sweep files (``[set]``, ``[grid]``), the command line (``--set KEY=VALUE``,
read by :func:`parse_set` with the same TOML value syntax) and the Gymnasium env. An error an
override causes names it: by default `` (from override PATH = VALUE)``; a caller passes
``origin`` to say where it came from instead (``(from --set model.effects=replace)``).
"""

from __future__ import annotations

import copy
import datetime as dt
import math
import re
import tomllib
import typing
from collections.abc import Callable, Mapping

from minisim.scenario.checker import Checker, join
from minisim.scenario.errors import Issue, ScenarioError

__all__ = [
    "Origin",
    "apply_overrides",
    "format_set",
    "format_value",
    "note_maker",
    "parse_set",
    "path_tokens",
    "set_path",
]

#: Where overrides come from, for their error notes: ``None`` (the default wording), a label
#: for all of them (``"--set"`` gives ``(from --set PATH=VALUE)``), or each path's own text
#: (``{"duration": "--duration 1d"}``; a path not in it gets the default wording).
Origin = str | Mapping[str, str] | None

_SEGMENT = re.compile(r'(?:"([^"]+)"|([^."\[\]]+))((?:\[\d+\])*)')
_PATH_HELP = 'expected a dotted key path such as "perception.user.miss_rate" or "person[0].jitter"'
_BARE_KEY = re.compile(r"[A-Za-z0-9_-]+")
#: A value that is not TOML is read as a string unless it starts like a TOML string, array or
#: inline table (then it is a mistake in one, reported as such).
_NOT_BARE = ('"', "'", "[", "{")


def path_tokens(path: str) -> list[str | int]:
    """``"person[0].jitter"`` -> ``["person", 0, "jitter"]``, and a quoted segment as TOML
    spells a key that is not bare (``learners."a b".kind``); ``ValueError`` if malformed."""
    tokens: list[str | int] = []
    at = 0
    while True:
        match = _SEGMENT.match(path, at)
        if match is None:
            raise ValueError(_PATH_HELP)
        quoted, bare, indices = match.groups()
        tokens.append(quoted if quoted is not None else bare)
        tokens.extend(int(i) for i in re.findall(r"\[(\d+)\]", indices))
        at = match.end()
        if at == len(path):
            return tokens
        if path[at] != "." or at + 1 == len(path):
            raise ValueError(_PATH_HELP)
        at += 1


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


def note_maker(origin: Origin) -> Callable[[str, object], str]:
    """How an issue names the override at ``path`` with ``value`` that caused it."""

    def note(path: str, value: object) -> str:
        if isinstance(origin, str):
            return f" (from {origin} {format_set(path, value)})"
        if origin is not None and path in origin:
            return f" (from {origin[path]})"
        return f" (from override {path} = {value!r})"

    return note


def apply_overrides(ck: Checker, raw: dict[str, object]) -> None:
    """Set ``ck.overrides`` on ``raw``; one that cannot be set is an issue naming it."""
    for path, value in ck.overrides.items():
        note = ck.note(path, value)
        try:
            if path_tokens(path)[0] == "extends":
                raise ValueError("extends is read from the file, before overrides apply")
            set_path(raw, path, value)
        except ValueError as err:
            message = f"cannot apply this override: {err}{note}"
            ck.issues.append(Issue(ck.source, path, message, override=path, note=note))


def parse_set(text: str) -> tuple[str, object]:
    """``("perception.user.miss_rate", 0.2)`` from the option ``--set`` text
    ``"perception.user.miss_rate=0.2"``.

    Split at the first ``=``; the path must be a dotted key path and the value is read as a
    TOML value, exactly as a sweep file's ``[set]`` values (``0.2``, ``true``, ``"1d"``,
    ``["08:00-09:00"]``, ``{ dist = "fixed", value = "1s" }``); a bare word that is not TOML
    (``replace``, ``1h``, ``08:00-09:00``) is the string it spells. Raises
    :class:`ScenarioError` naming the option otherwise.
    """
    option = f"--set {text}"
    path, equals, value = text.partition("=")
    path, value = path.strip(), value.strip()
    if not equals or not path:
        raise ScenarioError(
            option, "", "expected KEY=VALUE, e.g. --set perception.user.miss_rate=0.2"
        )
    try:
        path_tokens(path)
    except ValueError as err:
        raise ScenarioError(option, "", str(err)) from None
    if not value:
        raise ScenarioError(
            option, "", 'expected a value after "=" (an empty string is written "")'
        )
    try:
        table = tomllib.loads(f"v = {value}")
    except tomllib.TOMLDecodeError as err:
        if value.startswith(_NOT_BARE) or "\n" in value:
            reason = re.sub(r"\s*\(at .*\)$", "", str(err))
            raise ScenarioError(option, "", f"expected a TOML value: {reason}") from None
        return path, value
    except RecursionError:
        raise ScenarioError(option, "", "expected a TOML value: nested too deep") from None
    if list(table) != ["v"]:
        raise ScenarioError(option, "", 'expected one TOML value after "="')
    return path, table["v"]


def format_set(path: str, value: object) -> str:
    """``PATH=VALUE`` as :func:`parse_set` reads it back (the option's own spelling)."""
    return f"{path}={format_value(value)}"


def format_value(value: object, *, bare: bool = True) -> str:
    """A value in TOML value syntax; with ``bare``, a string that reads back as itself is left
    unquoted (as :func:`parse_set` reads a bare word; never inside an array or a table)."""
    if isinstance(value, str):
        unquoted = (
            bare
            and value
            and value == value.strip()
            and not value.startswith(_NOT_BARE)
            and "\n" not in value
            and not _is_toml(value)
        )
        return value if unquoted else _quote(value)
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float) and not math.isfinite(value):
        return "nan" if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(format_value(v, bare=False) for v in value) + "]"
    if isinstance(value, Mapping):
        pairs = (
            f"{k if _BARE_KEY.fullmatch(k) else _quote(k)} = {format_value(v, bare=False)}"
            for k, v in value.items()
        )
        return "{ " + ", ".join(pairs) + " }" if value else "{}"
    if isinstance(value, dt.date | dt.time):
        return value.isoformat()
    return _quote(str(value))


def _quote(text: str) -> str:
    """A TOML basic string: backslash, quote and control characters escaped."""
    escaped = text.replace("\\", "\\\\").replace('"', '\\"')
    return '"' + re.sub(r"[\x00-\x1f\x7f]", lambda m: f"\\u{ord(m.group()):04x}", escaped) + '"'


def _is_toml(text: str) -> bool:
    try:
        tomllib.loads(f"v = {text}")
    except (tomllib.TOMLDecodeError, RecursionError):
        return False
    return True
