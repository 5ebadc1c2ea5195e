"""The entry points: a scenario file (or its text) in, one frozen :class:`Scenario` out.

Order: read the TOML, merge what it ``extends`` under it, set the overrides, check everything.
``source_text`` and ``source_path`` keep the file as written so that a caller (the Gymnasium
env) can re-parse it with other overrides; ``source_path`` lets its ``extends`` resolve again.
"""

from __future__ import annotations

import copy
import datetime as dt
import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import attrs

from minisim.model.config import Scenario
from minisim.scenario import convert as cv
from minisim.scenario.checker import Checker
from minisim.scenario.errors import Issue, ScenarioError, error_from_issues
from minisim.scenario.extends import resolve_extends
from minisim.scenario.overrides import Origin, apply_overrides, note_maker, path_tokens
from minisim.scenario.toml_text import read_file, read_toml
from minisim.scenario.top import scenario

__all__ = ["load_scenario", "parse_scenario"]


def parse_scenario(
    text: str,
    source: str,
    overrides: Mapping[str, object] | None = None,
    *,
    origin: Origin = None,
    own_values: bool = False,
) -> Scenario:
    """The scenario in TOML ``text`` (read from ``source``, which names it in errors, gives the
    default name and locates the file it ``extends``), with ``overrides`` (dotted key paths)
    applied after the merge and before checking. ``origin`` says where the overrides come from
    in the errors they cause (see :data:`minisim.scenario.overrides.Origin`).

    ``own_values`` (a command line's options): a mistake in the file's own value at a key an
    override replaces is named too (it would surface on the next run without the option), and
    a run made shorter (``duration`` alone overridden) warns of a day away or an event outside
    it only if the file's own run has it outside too.

    Raises :class:`ScenarioError` listing every problem found.
    """
    resolved = resolve_extends(read_toml(text, source), source)
    own = copy.deepcopy(resolved.raw) if overrides and own_values else None
    ck = Checker(source, overrides, note=note_maker(origin), sources=resolved.sources)
    if own is not None and "duration" in ck.overrides and "start" not in ck.overrides:
        ck.own_span = _own_span(own)
    apply_overrides(ck, resolved.raw)
    # the default name is the file's, read as UTF-8 whatever the locale (not its surrogates)
    stem = os.fsencode(Path(source).stem).decode("utf-8", "replace")
    built = scenario(ck, resolved.raw, stem)
    if own is not None and any(_present(own, path) for path in ck.overrides):
        ck.issues += _replaced(_file_alone(own, source, resolved.sources, stem), ck)
    if ck.issues:
        raise error_from_issues(name_people(ck.issues, resolved.raw))
    return attrs.evolve(built, source_path=source, source_text=text, extends_sources=resolved.files)


def _own_span(raw: Mapping[str, object]) -> tuple[dt.datetime, dt.datetime] | None:
    """The run the file itself describes (its start and duration), or None if unreadable."""
    try:
        first = cv.start(raw["start"]) if "start" in raw else Scenario.__attrs_attrs__.start.default
        ms = cv.duration()(raw["duration"]) if "duration" in raw else _DURATION_DEFAULT
    except (ValueError, TypeError):
        return None
    return first, first + dt.timedelta(milliseconds=ms)


def _present(raw: Mapping[str, object], path: str) -> bool:
    """Whether the file holds a value at ``path``."""
    node: object = raw
    try:
        for token in path_tokens(path):
            if isinstance(token, int):
                if not isinstance(node, list) or not 0 <= token < len(node):
                    return False
            elif not isinstance(node, dict) or token not in node:
                return False
            node = node[token]  # type: ignore[index]
    except ValueError:
        return False
    return True


def _file_alone(
    raw: dict[str, object], source: str, sources: Mapping[str, str], stem: str
) -> list[Issue]:
    """The file's own problems, without the overrides."""
    ck = Checker(source, None, sources=sources)
    scenario(ck, raw, stem)
    return name_people(ck.issues, raw)


def _replaced(own: list[Issue], overridden: Checker) -> list[Issue]:
    """The problems of the file's own values at the keys the overrides replace."""
    paths = list(overridden.overrides.items())
    out = []
    for issue in own:
        for path, value in paths:
            if issue.key == path or issue.key.startswith((f"{path}.", f"{path}[")):
                origin = overridden.note(path, value).strip().removeprefix("(").removesuffix(")")
                message = f"{issue.message} (the file's own value; this run takes it {origin})"
                out.append(attrs.evolve(issue, message=message))
                break
    return out


_DURATION_DEFAULT = Scenario.__attrs_attrs__.duration_ms.default
_PERSON = re.compile(r"person\[(\d+)\](?:\.(.*))?$")


def name_people(issues: Sequence[Issue], raw: Mapping[str, object]) -> list[Issue]:
    """The issues, a person's shown by their name: ``person "Ana": visits[1]`` rather than
    ``person[0].visits[1]`` (a user thinks of Ana, not of the first table)."""
    people = raw.get("person")
    out = []
    for issue in issues:
        m = _PERSON.match(issue.key)
        entry = None
        if m and isinstance(people, list) and int(m[1]) < len(people):
            entry = people[int(m[1])]
        name = entry.get("name") if isinstance(entry, dict) else None
        printable = isinstance(name, str) and name.isprintable()
        if printable and name.strip() and m:
            shown = f'person "{name}"' + (f": {m[2]}" if m[2] else "")
            issue = attrs.evolve(issue, label=shown)
        out.append(issue)
    return out


def load_scenario(
    path: str | Path,
    overrides: Mapping[str, object] | None = None,
    *,
    origin: Origin = None,
    own_values: bool = False,
) -> Scenario:
    """The scenario in the TOML file at ``path`` (see :func:`parse_scenario`)."""
    source = str(path)
    text = read_file(path, ScenarioError, "scenario file")
    return parse_scenario(text, source, overrides, origin=origin, own_values=own_values)
