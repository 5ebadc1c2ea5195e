"""TOML text in, a plain ``dict`` out, or one located :class:`ScenarioError`.

Shared by scenario and sweep files: a syntax error names its line and column.
"""

from __future__ import annotations

import re
import tomllib
from typing import Any

from minisim.scenario.errors import ScenarioError

__all__ = ["read_toml", "syntax_error"]

_TOML_POSITION = re.compile(r"\s*\(at line (\d+), column (\d+)\)$")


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
    return ScenarioError(source, "", f"invalid TOML: {message}", line=line, column=column)


def read_toml(text: str, source: str) -> dict[str, Any]:
    """The document in ``text`` (read from ``source``, which names it in errors).

    Raises :class:`ScenarioError` for a syntax error.
    """
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise syntax_error(source, text, err) from None
