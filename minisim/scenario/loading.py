"""The entry points: a scenario file (or its text) in, one frozen :class:`Scenario` out.

Order: read the TOML, merge what it ``extends`` under it, set the overrides, check everything.
``source_text`` and ``source_path`` keep the file as written so that a caller (the Gymnasium
env) can re-parse it with other overrides; ``source_path`` lets its ``extends`` resolve again.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping, Sequence
from pathlib import Path

import attrs

from minisim.model.config import Scenario
from minisim.scenario.checker import Checker
from minisim.scenario.errors import Issue, ScenarioError, error_from_issues
from minisim.scenario.extends import resolve_extends
from minisim.scenario.overrides import Origin, apply_overrides, note_maker
from minisim.scenario.toml_text import read_file, read_toml
from minisim.scenario.top import scenario

__all__ = ["load_scenario", "parse_scenario"]


def parse_scenario(
    text: str,
    source: str,
    overrides: Mapping[str, object] | None = None,
    *,
    origin: Origin = None,
) -> Scenario:
    """The scenario in TOML ``text`` (read from ``source``, which names it in errors, gives the
    default name and locates the file it ``extends``), with ``overrides`` (dotted key paths)
    applied after the merge and before checking. ``origin`` says where the overrides come from
    in the errors they cause (see :data:`minisim.scenario.overrides.Origin`).

    Raises :class:`ScenarioError` listing every problem found.
    """
    resolved = resolve_extends(read_toml(text, source), source)
    ck = Checker(source, overrides, note=note_maker(origin), sources=resolved.sources)
    apply_overrides(ck, resolved.raw)
    # the default name is the file's, read as UTF-8 whatever the locale (not its surrogates)
    stem = os.fsencode(Path(source).stem).decode("utf-8", "replace")
    built = scenario(ck, resolved.raw, stem)
    if overrides:
        own_issues, own_warnings = _file_alone(text, source, stem)
        ck.issues += _replaced(own_issues, ck)
        if "duration" in overrides and "start" not in overrides and not ck.issues:
            # A run cut shorter (--duration 6h) leaves a routine's later days away outside
            # it, as meant: keep a warning about the run's span only if the file's own span
            # has it too (D-29's warnings are all about the span).
            own = {_complaint(w) for w in own_warnings}
            kept = tuple(w for w in built.warnings if _complaint(w) in own)
            built = attrs.evolve(built, warnings=kept)
    if ck.issues:
        raise error_from_issues(name_people(ck.issues, resolved.raw))
    return attrs.evolve(built, source_path=source, source_text=text, extends_sources=resolved.files)


def _file_alone(text: str, source: str, stem: str) -> tuple[list[Issue], tuple[str, ...]]:
    """The file's problems and warnings without the overrides."""
    resolved = resolve_extends(read_toml(text, source), source)
    ck = Checker(source, None, sources=resolved.sources)
    built = scenario(ck, resolved.raw, stem)
    warnings = () if ck.issues else built.warnings
    return name_people(ck.issues, resolved.raw), warnings


_SPAN = re.compile(r" (is outside the run|has no event|ha(s|ve) no occurrence) .*$")


def _complaint(warning: str) -> str:
    """A warning without the span it names: the same complaint over another span."""
    return _SPAN.sub(r" \1", warning)


def _replaced(own: list[Issue], overridden: Checker) -> list[Issue]:
    """The problems of the file's own values at the keys the overrides replace: a mistake in
    the file is named even on a command line that sets the key (it would surface on the next
    run without the option)."""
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
) -> Scenario:
    """The scenario in the TOML file at ``path`` (see :func:`parse_scenario`)."""
    source = str(path)
    text = read_file(path, ScenarioError, "scenario file")
    return parse_scenario(text, source, overrides, origin=origin)
