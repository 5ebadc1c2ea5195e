"""TOML text in, a plain ``dict`` out, or one located :class:`ScenarioError` (never a traceback).

Shared by scenario and sweep files. What a user may hand over besides valid TOML is handled here:
a UTF-8 byte-order mark (which editors on Windows write, and ``tomllib`` calls an "Invalid
statement") is skipped; a syntax error names its line and column; nesting deeper than any file
needs (``x = [[[[...]]]]`` thousands deep, or as many dotted keys) is one error at the place it
starts, rather than a ``RecursionError`` from the parser or later from a walker or ``deepcopy``.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path
from typing import Any

from minisim.scenario.errors import ScenarioError, error_from_issues
from minisim.textfile import TextFileError, read_text

__all__ = ["MAX_DEPTH", "read_file", "read_table", "read_toml", "syntax_error"]

#: Arrays and tables inside one another, at most (no key of a scenario or a sweep needs 8).
MAX_DEPTH = 32
#: Deeper than this, a document is refused before the parser sees it (it would recurse).
_PARSER_DEPTH = 100
_BOM = "\ufeff"
_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")
_TOO_DEEP = (
    f"expected arrays and tables nested at most {MAX_DEPTH} deep "
    "(no key needs more than a few levels)"
)


def syntax_error(source: str, text: str, err: tomllib.TOMLDecodeError) -> ScenarioError:
    """``err`` as a :class:`ScenarioError` at its line and column of ``text``."""
    message = str(err)
    match = _TOML_POSITION.search(message)
    if match:
        line, column = int(match.group(1)), int(match.group(2))
        message = message[: match.start()]
    else:  # "(at end of document)"
        message = message.replace(" (at end of document)", " at the end of the file")
        line, column = text.count("\n") + 1, len(text) - text.rfind("\n")
    lines = text.splitlines()
    if 1 <= line <= len(lines):
        bare = _BARE_DURATION.search(lines[line - 1])
        if bare:  # duration = 2d: TOML has no such value
            message += f' (durations are strings: "{bare[1]}")'
    return ScenarioError(source, "", f"invalid TOML: {message}", line=line, column=column)


#: ``key = 2d`` or ``jitter = 15 min``: a duration written without its quotes.
_BARE_DURATION = re.compile(r"=\s*(\d+(?:\.\d+)?\s*[A-Za-z]+(?:\s*\d+\s*[A-Za-z]+)*)\s*(?:#.*)?$")


def read_toml(text: str, source: str) -> dict[str, Any]:
    """The document in ``text`` (read from ``source``, which names it in errors).

    Raises :class:`ScenarioError` for a syntax error or a document nested deeper than
    :data:`MAX_DEPTH`.
    """
    text = text.removeprefix(_BOM)
    # Nesting the parser would recurse through is refused before it starts: a RecursionError
    # caught afterwards can leave a thread too near its limit for the next deep call (seen as
    # a pickling error in a pytest-xdist worker).
    if text.count("[") + text.count("{") > _PARSER_DEPTH and _deep_position(
        text, _PARSER_DEPTH
    ) != (None, None):
        line, column = _deep_position(text)
        raise ScenarioError(source, "", f"invalid TOML: {_TOO_DEEP}", line=line, column=column)
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise syntax_error(source, text, err) from None
    except ValueError as err:  # an integer of thousands of digits (Python's conversion limit)
        raise ScenarioError(
            source, "", f"invalid TOML: a number too long to read ({err}); no value needs it"
        ) from None
    except RecursionError:
        line, column = _deep_position(text)
        raise ScenarioError(
            source, "", f"invalid TOML: {_TOO_DEEP}", line=line, column=column
        ) from None
    deep = _too_deep(raw)
    if deep is not None:
        raise ScenarioError(source, deep, _TOO_DEEP)
    return raw


def _too_deep(raw: dict[str, Any]) -> str | None:
    """The key path (cut at :data:`MAX_DEPTH`) of a value nested too deep, walked without
    recursion so that depth itself cannot break the check."""
    stack: list[tuple[object, str, int]] = [(raw, "", 0)]
    while stack:
        node, key, depth = stack.pop()
        if depth > MAX_DEPTH:
            return key
        if isinstance(node, dict):
            stack.extend((v, f"{key}.{k}" if key else k, depth + 1) for k, v in node.items())
        elif isinstance(node, list):
            stack.extend((v, f"{key}[{i}]", depth + 1) for i, v in enumerate(node))
    return None


def _deep_position(text: str, limit: int = MAX_DEPTH) -> tuple[int | None, int | None]:
    """Line and column where ``[`` and ``{`` first nest deeper than ``limit``, skipping strings
    and comments (None, None: they never do)."""
    depth, i, n = 0, 0, len(text)
    while i < n:
        c = text[i]
        if c == "#":
            i = text.find("\n", i)
            i = n if i < 0 else i
        elif c in "\"'":
            i = _string_end(text, i)
            continue
        elif c in "[{":
            depth += 1
            if depth > limit:
                return text.count("\n", 0, i) + 1, i - text.rfind("\n", 0, i)
        elif c in "]}":
            depth = max(depth - 1, 0)
        i += 1
    return None, None


def _string_end(text: str, i: int) -> int:
    """The index just past the string that starts at ``text[i]``."""
    quote = text[i]
    delimiter = quote * 3 if text.startswith(quote * 3, i) else quote
    j = i + len(delimiter)
    while j < len(text):
        if quote == '"' and text[j] == "\\":
            j += 2
        elif text.startswith(delimiter, j):
            return j + len(delimiter)
        elif text[j] == "\n" and len(delimiter) == 1:
            return j
        else:
            j += 1
    return j


def read_file(path: str | Path, error: type[ScenarioError], what: str) -> str:
    """The text of the ``what`` file at ``path`` (:func:`minisim.textfile.read_text`: a regular
    file of at most a megabyte, UTF-8), or one ``error`` saying why not."""
    try:
        return read_text(path)
    except TextFileError as err:
        reason = str(err)
        if reason.startswith(("not ", "over ")):
            raise error(str(path), "", f"is {reason}: not a {what}") from None
        raise error(str(path), "", f"cannot read the {what}: {reason}") from None


def read_table(text: str, source: str | Path, error: type[ScenarioError]) -> dict[str, Any]:
    """:func:`read_toml`, its problems raised as ``error`` (a sweep's, a study's ...)."""
    try:
        return read_toml(text, str(source))
    except ScenarioError as err:
        raise error_from_issues(err.issues, error) from None
