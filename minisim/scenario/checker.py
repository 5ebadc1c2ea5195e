"""The walker that checks a TOML document and collects every problem with its key path.

Shared by scenario and sweep files, so both word their messages alike: what was expected, what
was found (:func:`found`), and a did-you-mean for a near miss (:func:`suggest`). Converters raise
``ValueError`` (:class:`Invalid` to locate the problem inside a compound value); the checker
turns them into :class:`Issue`\\ s and marks the value :data:`BAD` so the walk goes on.
"""

from __future__ import annotations

import datetime as dt
import difflib
import json
import typing
from collections.abc import Callable, Collection, Iterable, Mapping

from minisim.scenario.errors import Issue

__all__ = [
    "BAD",
    "Checker",
    "Invalid",
    "PathIndex",
    "alternatives",
    "found",
    "holder",
    "join",
    "suggest",
]

Convert = Callable[[object], typing.Any]

#: An invalid value, already reported.
BAD: typing.Any = object()


class Invalid(ValueError):
    """A bad value; ``at`` locates it inside the value (``"[1]"``, ``".low"``) when compound."""

    def __init__(self, message: str, at: str = "") -> None:
        super().__init__(message)
        self.at = at


def join(key: str, name: str) -> str:
    """The key path of ``name`` inside the table at ``key`` (``""`` is the top level)."""
    return f"{key}.{name}" if key else name


def found(value: object) -> str:
    """How a TOML value is shown in a message: what was found, with its type when that helps."""
    if isinstance(value, bool):
        return f"{str(value).lower()} (a boolean)"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return f"{json.dumps(value, ensure_ascii=False)} (a string)"
    if isinstance(value, list | tuple):
        return f"an array of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    if isinstance(value, dt.date | dt.time):
        return f"{value.isoformat()} (a {type(value).__name__})"
    return repr(value)


def alternatives(options: Iterable[str]) -> str:
    """``"a", "b" or "c"``."""
    quoted = [f'"{o}"' for o in options]
    return quoted[0] if len(quoted) == 1 else ", ".join(quoted[:-1]) + " or " + quoted[-1]


def suggest(word: object, options: Iterable[str]) -> str:
    """`` (did you mean "x"?)`` for a near miss among ``options``, else ``""``."""
    if not isinstance(word, str):
        return ""
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f' (did you mean "{close[0]}"?)' if close else ""


def holder(sources: Mapping[str, str], key: str, default: str) -> str:
    """The file of ``key`` in ``sources``: that of its longest recorded prefix, else
    ``default`` (``person[1].visits[0]`` is held where ``person`` is)."""
    while key:
        if key in sources:
            return sources[key]
        cut = max(key.rfind("."), key.rfind("["))
        key = key[:cut] if cut > 0 else ""
    return default


def _covers(path: str, key: str) -> bool:
    """Whether an override at ``path`` and an issue at ``key`` concern the same setting."""
    return (
        path == key
        or key.startswith((path + ".", path + "["))
        or (bool(key) and path.startswith((key + ".", key + "[")))
    )


class PathIndex:
    """Dotted key paths in the order added, looked up by :func:`_covers`'s overlap (the same
    path, one holding the other) in time linear in the key's length, not in the number of
    paths: a file with thousands of overrides is checked in a moment, not in quadratic time."""

    def __init__(self, paths: Iterable[str] = ()) -> None:
        self._paths: list[str] = []
        self._order: dict[str, int] = {}
        self._below: dict[str, int] = {}  # a proper prefix -> the first path under it
        for path in paths:
            self.add(path)

    def add(self, path: str) -> None:
        if path in self._order:
            return
        n = self._order[path] = len(self._paths)
        self._paths.append(path)
        for i, ch in enumerate(path):
            if ch in ".[":
                self._below.setdefault(path[:i], n)

    def first_overlap(self, key: str) -> str | None:
        """The first path added that is ``key``, holds it or (``key`` non-empty) is held by it;
        None if there is none."""
        order = self._order
        best = order.get(key)
        for i, ch in enumerate(key):
            if ch in ".[":
                j = order.get(key[:i])
                if j is not None and (best is None or j < best):
                    best = j
        if key:
            j = self._below.get(key)
            if j is not None and (best is None or j < best):
                best = j
        return None if best is None else self._paths[best]


class Checker:
    """Collects issues as the walker goes, so all of them are reported together.

    ``overrides`` (dotted path -> value) name themselves in the issues they cause: the file may
    not hold the bad value. ``note(path, value)`` words that note (default: `` (from override
    PATH = VALUE)``). ``sources`` maps key paths to the file that holds them (a scenario that
    ``extends`` another), so an inherited key is blamed on its own file.
    """

    def __init__(
        self,
        source: str,
        overrides: Mapping[str, object] | None = None,
        *,
        note: Callable[[str, object], str] | None = None,
        sources: Mapping[str, str] | None = None,
    ) -> None:
        self.source = source
        self.overrides = dict(overrides or {})
        self._override_index = PathIndex(self.overrides)
        self.note = note or (lambda path, value: f" (from override {path} = {value!r})")
        self.sources = dict(sources or {})
        self.issues: list[Issue] = []
        #: The file's own run (start, end) when an override changed only its length: what
        #: lies outside the shorter run but inside this one warns of nothing (calendars.check).
        self.own_span: tuple[dt.datetime, dt.datetime] | None = None

    def source_of(self, key: str) -> str:
        """The file holding ``key`` (see :func:`holder`)."""
        return holder(self.sources, key, self.source)

    def error(self, key: str, message: str) -> None:
        """Report ``message`` at ``key``, naming the override it comes from, if any (the first
        given that :func:`_covers` it)."""
        path = self._override_index.first_overlap(key)
        if path is not None:
            note = self.note(path, self.overrides[path])
            self.issues.append(Issue(self.source, key, message + note, override=path, note=note))
            return
        self.issues.append(Issue(self.source_of(key), key, message))

    def value(self, raw: object, key: str, convert: Convert) -> typing.Any:
        """``convert(raw)``, or :data:`BAD` after reporting why it is not acceptable."""
        try:
            return convert(raw)
        except ValueError as err:
            self.error(key + getattr(err, "at", ""), str(err))
            return BAD

    def count(self, raw: object, key: str, low: int, high: int) -> int | None:
        """``raw`` if it is an integer from ``low`` to ``high`` (never a boolean), else ``None``
        after reporting it. Every count a plan file gives has a maximum far above any use (each
        file says why its own): a typo such as ``seeds = 1000000000000`` is refused at once
        instead of filling the memory while the plan is built."""
        if isinstance(raw, bool) or not isinstance(raw, int) or not low <= raw <= high:
            shown = found(raw)
            if isinstance(raw, int) and not isinstance(raw, bool) and len(shown) > 40:
                shown = f"an integer of {len(shown.lstrip('-'))} digits"
            self.error(key, f"expected an integer from {low} to {high:,}, found {shown}")
            return None
        return raw

    def table(self, raw: object, key: str) -> dict[str, object]:
        """``raw`` as a table; a non-table is reported and read as an empty one."""
        if isinstance(raw, dict):
            return raw
        self.error(key, f"expected a table, found {found(raw)}")
        return {}

    def section(self, parent: Mapping[str, object], name: str, key: str) -> dict[str, object]:
        """The sub-table ``name`` of ``parent`` (empty when absent)."""
        return self.table(parent[name], join(key, name)) if name in parent else {}

    def unknown(
        self, table: Mapping[str, object], key: str, allowed: Collection[str], what: str = "key"
    ) -> None:
        """Report every key of ``table`` not in ``allowed``, with a did-you-mean."""
        for name in table:
            if name not in allowed:
                head = name.partition(".")[0]
                hint = (  # '"model.tick" = 1' in TOML, or --set '"model.tick"=1s'
                    f"; a quoted key is one key: write {name} unquoted for key "
                    f'"{name.partition(".")[2]}" of "{head}"'
                    if "." in name and head in allowed
                    else ""
                )
                self.error(
                    join(key, name),
                    f'unknown {what} "{name}"{"" if hint else suggest(name, allowed)}{hint}; '
                    f"expected one of {', '.join(allowed)}",
                )

    def fields(
        self,
        table: Mapping[str, object],
        key: str,
        spec: Mapping[str, tuple[str, Convert]],
        extra: Collection[str] = (),
    ) -> dict[str, typing.Any]:
        """Converted values of the keys in ``spec`` present in ``table``, by attribute name.

        Keys in ``extra`` are handled by the caller; any other key is reported as unknown.
        """
        self.unknown(table, key, [*spec, *extra])
        changes = {}
        for name, (attribute, convert) in spec.items():
            if name in table:
                converted = self.value(table[name], join(key, name), convert)
                if converted is not BAD:
                    changes[attribute] = converted
        return changes
