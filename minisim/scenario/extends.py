"""``extends = "other.toml"``: a scenario that states only what it changes from another.

The parent's raw TOML (its own ``extends`` resolved first, so chains work) is merged under the
child's *before* anything is checked: tables merge key by key, while arrays (``[[person]]``
included) and distribution tables (those with a ``dist`` key, a value in their own right, as in
a sweep's ``[set]``) replace the parent's whole. ``name`` is never inherited: a variant is its
own run and defaults to its own file name. The path is relative to the file that says it.
Every inherited key remembers its file, so a problem in it is reported against that file.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import attrs

from minisim.scenario.checker import found, holder, join
from minisim.scenario.errors import ScenarioError
from minisim.scenario.toml_text import read_toml
from minisim.textfile import TextFileError, read_text

__all__ = ["MAX_CHAIN", "Resolved", "resolve_extends"]

_EXPECTED = "expected the path of a scenario file, relative to this file"
#: Files in one chain of extends, at most (a variant of a variant is common; 32 is not).
MAX_CHAIN = 32


@attrs.frozen
class Resolved:
    """A document merged onto what it extends.

    ``sources``: the file of every key that comes from another file (key path -> file; a key
    not listed is the document's own); ``files``: the files extended, nearest first, as
    ``(path, text)``.
    """

    raw: dict[str, Any]
    sources: dict[str, str]
    files: tuple[tuple[str, str], ...] = ()


def resolve_extends(
    raw: dict[str, Any], source: str, *, _chain: tuple[tuple[str, str], ...] = ()
) -> Resolved:
    """``raw`` (read from ``source``) merged onto what it extends.

    Raises :class:`ScenarioError` at key ``extends`` of the file that says it, for a path that
    is not a string, a file that cannot be read, a cycle, or a chain longer than
    :data:`MAX_CHAIN` (a recursion limit would be a traceback).
    """
    if "extends" not in raw:
        return Resolved(raw, {})
    child = dict(raw)
    target = child.pop("extends")
    if not isinstance(target, str) or not target.strip():
        raise ScenarioError(source, "extends", f"{_EXPECTED}, found {found(target)}")
    chain = (*_chain, (os.path.realpath(source), source))
    if len(chain) > MAX_CHAIN:
        raise ScenarioError(
            source, "extends", f"expected a chain of at most {MAX_CHAIN} files extending others"
        )
    parent = str(Path(source).parent / target)
    seen = [real for real, _ in chain]
    if os.path.realpath(parent) in seen:
        loop = [shown for _, shown in chain[seen.index(os.path.realpath(parent)) :]]
        raise ScenarioError(
            source,
            "extends",
            f"{_EXPECTED} that does not extend this one; found a cycle: "
            + " -> ".join([*loop, parent]),
        )
    try:
        text = read_text(parent)
    except TextFileError as err:
        raise ScenarioError(
            source, "extends", f"{_EXPECTED}; cannot read {parent}: {err}"
        ) from None
    above = resolve_extends(read_toml(text, parent), parent, _chain=chain)
    inherited = above.raw
    inherited.pop("name", None)
    sources = {path: holder(above.sources, path, parent) for path in _paths(inherited)}
    merged = _merge(inherited, child, "", sources)
    return Resolved(merged, sources, ((parent, text), *above.files))


def _paths(table: dict[str, Any], key: str = "") -> list[str]:
    """Every key path of ``table``'s tables and values (arrays are values: not entered)."""
    out = []
    for name, value in table.items():
        path = join(key, name)
        out.append(path)
        if isinstance(value, dict):
            out += _paths(value, path)
    return out


def _merge(
    parent: dict[str, Any], child: dict[str, Any], key: str, sources: dict[str, str]
) -> dict[str, Any]:
    """``child`` deeply onto ``parent``; the keys ``child`` sets are dropped from ``sources``."""
    out = dict(parent)
    for name, value in child.items():
        path = join(key, name)
        below = out.get(name)
        sources.pop(path, None)
        if _mergeable(below) and _mergeable(value):
            out[name] = _merge(below, value, path, sources)
        else:
            out[name] = value
            for inner in [p for p in sources if p.startswith((path + ".", path + "["))]:
                del sources[inner]
    return out


def _mergeable(value: object) -> bool:
    return isinstance(value, dict) and "dist" not in value
