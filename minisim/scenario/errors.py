"""The errors of scenario (and sweep) files: every problem located by file and key path.

A file is checked whole and every problem is reported together (``<file>: <key>: <message>``,
one per line) so that a user fixes it in one pass; :class:`ScenarioError` carries them all.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

import attrs

__all__ = ["SHOWN", "Issue", "ScenarioError", "error_from_issues"]

#: How many problems ``str(ScenarioError)`` lists before one "… and N more problems" line: a file
#: with thousands of problems prints in a moment, and its first ones are the ones to fix.
SHOWN = 20


@attrs.frozen
class Issue:
    """One problem in a scenario: where (file and key path, or line and column) and what.

    ``override`` is the dotted path of the override the problem comes from ("" if none) and
    ``note`` the end of ``message`` that names it, so a caller that made the override (a sweep)
    can blame its own key and show the message without the note.
    """

    source: str
    key: str
    message: str
    line: int | None = None
    column: int | None = None
    override: str = ""
    note: str = ""
    #: How the key is shown, when it reads better than the path: ``person "Ana": visits[1]``
    #: for ``person[0].visits[1]`` (the key stays the path, for callers that match on it).
    label: str = ""

    def __str__(self) -> str:
        where = self.source if self.line is None else f"{self.source}:{self.line}:{self.column}"
        key = self.label or self.key
        return f"{where}: {key}: {self.message}" if key else f"{where}: {self.message}"

    def without_note(self) -> Issue:
        """The same problem without the note naming its override."""
        return attrs.evolve(self, message=self.message.removesuffix(self.note), note="")


class ScenarioError(Exception):
    """A scenario that cannot be used, with every problem found (``issues``, in file order).

    ``source``, ``key`` and ``message`` are those of the first issue, for callers that show one;
    ``str()`` lists them one per line, as ``<file>: <key>: <message>``: all of them up to
    :data:`SHOWN`, else the first :data:`SHOWN` and a line "… and N more problems"
    (``issues`` always holds every one).
    """

    def __init__(
        self,
        source: str,
        key: str,
        message: str,
        *,
        line: int | None = None,
        column: int | None = None,
        issues: Sequence[Issue] = (),
    ) -> None:
        self.source, self.key, self.message = source, key, message
        self.line, self.column = line, column
        self.issues: tuple[Issue, ...] = tuple(issues) or (
            Issue(source, key, message, line, column),
        )
        super().__init__(str(self))

    def __str__(self) -> str:
        lines = [str(issue) for issue in self.issues[:SHOWN]]
        more = len(self.issues) - SHOWN
        if more > 0:
            lines.append(f"… and {more} more problem{'s' if more > 1 else ''}")
        return "\n".join(lines)

    def __reduce__(self) -> tuple[object, ...]:
        # Picklable (sweeps run in worker processes): rebuild from the issues.
        return (error_from_issues, (self.issues, type(self)))


E = TypeVar("E", bound=ScenarioError)


def error_from_issues(issues: Sequence[Issue], cls: type[E] = ScenarioError) -> E:  # type: ignore[assignment]
    """A ``cls`` (a :class:`ScenarioError` or subclass) listing ``issues``, the first shown."""
    first = issues[0]
    return cls(
        first.source,
        first.key,
        first.message,
        line=first.line,
        column=first.column,
        issues=issues,
    )
