"""``[[person]]``: the household (docs/model.md §10), scripted daily visits or Poisson arrivals.

Intervals are daily and may cross midnight, so "do they overlap" is asked modulo 24 h; an
overlap is reported against the earlier entry it clashes with.
"""

from __future__ import annotations

import bisect
import typing
from collections.abc import Callable, Mapping

from minisim import units
from minisim.model.config import Person, Poisson, RateWindow, Scripted, Visit
from minisim.rng import same_key
from minisim.scenario import calendars
from minisim.scenario import convert as cv
from minisim.scenario.checker import BAD, Checker, found

__all__ = ["PERSON_KEYS", "people"]

PERSON_KEYS = (
    "name",
    "visits",
    "jitter",
    "arrivals",
    "stay",
    "away",
    "from",
    "until",
    "perception",
    "calendar",
)


def _overlaps(a: tuple[int, int], b: tuple[int, int]) -> bool:
    """Whether two daily intervals share any instant on some day (modulo 24 h)."""
    return any(a[0] < b[1] + shift and b[0] + shift < a[1] for shift in (-units.DAY, 0, units.DAY))


def _intervals(
    ck: Checker,
    raw: object,
    key: str,
    what: str,
    item_key: Callable[[int], str],
    item: Callable[[Checker, object, str], typing.Any],
) -> list[tuple[int, typing.Any]]:
    """Parse a non-empty array of daily intervals; report those overlapping an earlier one on a
    day they share.

    ``item(ck, raw, key)`` returns ``(interval_text, (start, end), payload, days)`` or ``BAD``.
    Returns ``(index, parsed)`` for the valid entries that overlap no earlier one.
    """
    if not isinstance(raw, list | tuple) or not raw:
        ck.error(key, f"expected a non-empty array of {what}, found {found(raw)}")
        return []
    kept: dict[int, typing.Any] = {}
    # Per weekday, the kept intervals of that day never overlap one another, so sorted by start
    # they are sorted by end too: those a new interval meets (for one of the three day shifts)
    # are one contiguous run, found by bisection; the earliest entry among them is reported.
    starts: list[list[int]] = [[] for _ in range(7)]
    ends: list[list[int]] = [[] for _ in range(7)]
    index: list[list[int]] = [[] for _ in range(7)]
    for j, entry in enumerate(raw):
        parsed = item(ck, entry, f"{key}[{j}]")
        if parsed is BAD:
            continue
        lo, hi = parsed[1]
        days = sorted(parsed[3])
        clash = None
        for d in days:
            for shift in (-units.DAY, 0, units.DAY):
                # other overlaps [lo, hi) shifted: other.start + shift < hi, lo < other.end + shift
                first_end = bisect.bisect_right(ends[d], lo - shift)
                run = index[d][first_end : bisect.bisect_left(starts[d], hi - shift)]
                if run:
                    first = min(run)
                    clash = first if clash is None else min(clash, first)
        if clash is not None:
            ck.error(
                item_key(j),
                f'expected {what} that do not overlap (modulo 24 h), found "{parsed[0]}", '
                f'which overlaps {key.rpartition(".")[2]}[{clash}] ("{kept[clash][0]}")',
            )
            continue
        for d in days:
            at = bisect.bisect_left(starts[d], lo)
            starts[d].insert(at, lo)
            ends[d].insert(at, hi)
            index[d].insert(at, j)
        kept[j] = parsed
    return list(kept.items())


def _days(ck: Checker, table: Mapping[str, object], key: str) -> typing.Any:
    if "days" not in table:
        return units.ALL_DAYS
    return ck.value(table["days"], f"{key}.days", units.parse_days)


def _visit(ck: Checker, raw: object, key: str) -> typing.Any:
    """A visit: ``"HH:MM-HH:MM"`` (every day) or ``{ at = "HH:MM-HH:MM", days = "mon-fri" }``."""
    if isinstance(raw, dict):
        ck.unknown(raw, key, ("at", "days"))
        if "at" not in raw:
            ck.error(key, 'expected { at = "HH:MM-HH:MM", days = "mon-fri" }, missing at')
            return BAD
        span = ck.value(raw["at"], f"{key}.at", units.parse_interval)
        days = _days(ck, raw, key)
        return BAD if BAD in (span, days) else (raw["at"], span, None, days)
    span = ck.value(raw, key, units.parse_interval)
    return BAD if span is BAD else (raw, span, None, units.ALL_DAYS)


def _scripted(ck: Checker, table: Mapping[str, object], key: str) -> Scripted:
    changes: dict[str, typing.Any] = {}
    if "jitter" in table:
        jitter = ck.value(table["jitter"], f"{key}.jitter", cv.duration(positive=False))
        if jitter is not BAD:
            changes["jitter_ms"] = jitter
    visits = _intervals(
        ck,
        table["visits"],
        f"{key}.visits",
        "visits",
        lambda j: f"{key}.visits[{j}]",
        _visit,
    )
    spans = sorted((span, sorted(days)) for _, (_, span, _, days) in visits)
    return Scripted(visits=tuple(Visit(s, e, frozenset(d)) for (s, e), d in spans), **changes)


def _window(ck: Checker, raw: object, key: str) -> typing.Any:
    table = ck.table(raw, key)
    ck.unknown(table, key, ("between", "per_hour", "days"))
    missing = [name for name in ("between", "per_hour") if name not in table]
    if missing:
        ck.error(
            key,
            f'expected {{ between = "HH:MM-HH:MM", per_hour = <rate> }}, '
            f"missing {', '.join(missing)}",
        )
        return BAD
    span = ck.value(table["between"], f"{key}.between", units.parse_interval)
    # At most one arrival a second: more is no household, and the arrivals would never end.
    rate = ck.value(table["per_hour"], f"{key}.per_hour", cv.number(0, 3600))
    days = _days(ck, table, key)
    return BAD if BAD in (span, rate, days) else (table["between"], span, rate, days)


def _poisson(ck: Checker, table: Mapping[str, object], key: str) -> Poisson:
    changes: dict[str, typing.Any] = {}
    if "stay" in table:
        stay = cv.distribution(ck, table["stay"], f"{key}.stay")
        if stay is not BAD:
            changes["stay"] = stay
    windows = _intervals(
        ck,
        table["arrivals"],
        f"{key}.arrivals",
        "arrival windows",
        lambda j: f"{key}.arrivals[{j}].between",
        _window,
    )
    rates = sorted((span, rate, sorted(days)) for _, (_, span, rate, days) in windows)
    return Poisson(
        arrivals=tuple(RateWindow(s, e, r, frozenset(d)) for (s, e), r, d in rates), **changes
    )


def _person(ck: Checker, raw: object, key: str) -> Person:
    table = ck.table(raw, key)
    ck.unknown(table, key, PERSON_KEYS)
    name = BAD
    if "name" in table:
        name = ck.value(table["name"], f"{key}.name", cv.person_name)
    else:
        ck.error(f"{key}.name", "missing: every person needs a non-empty name")
    scripted, poisson = "visits" in table, "arrivals" in table
    dated = "calendar" in table
    if scripted and poisson:
        ck.error(key, "expected visits (scripted) or arrivals (Poisson), never both")
        return BAD
    if poisson and dated:
        ck.error(
            f"{key}.calendar", "a calendar combines with visits (a daily script), not arrivals"
        )
        return BAD
    if not (scripted or poisson or dated):
        ck.error(key, "expected visits (a daily script), arrivals (Poisson arrivals) or a calendar")
        return BAD
    wrong = ("jitter",) if poisson else ("stay",)
    other = "scripted people (visits)" if poisson else "Poisson people (arrivals)"
    for extra in (k for k in wrong if k in table):
        ck.error(f"{key}.{extra}", f"{extra} applies to {other} only")
    if dated and not scripted and "jitter" in table:
        ck.error(f"{key}.jitter", "jitter moves daily visits; a calendar's events are not moved")
    if scripted:
        schedule = _scripted(ck, table, key)
    elif poisson:
        schedule = _poisson(ck, table, key)
    else:  # a calendar alone: no daily visits
        schedule = Scripted(visits=())
    found_calendar = calendars.read(ck, table["calendar"], f"{key}.calendar") if dated else None
    dates = _dates(ck, table, key)
    seen = _perception(ck, table, key)
    if BAD in (name, dates, seen, found_calendar):
        return BAD
    return Person(name=name, schedule=schedule, perception=seen, calendar=found_calendar, **dates)


def _perception(ck: Checker, table: Mapping[str, object], key: str) -> typing.Any:
    """``perception = { miss_rate = 0.1, miss_length = "5s" }``: how well the detector sees this
    person (D-28); None when not given."""
    if "perception" not in table:
        return None
    where = f"{key}.perception"
    raw = ck.table(table["perception"], where)
    ck.unknown(raw, where, ("miss_rate", "miss_length"))
    if "miss_rate" not in raw:
        ck.error(
            where, 'expected { miss_rate = <fraction>, miss_length = "3s" }, missing miss_rate'
        )
        return BAD
    rate = ck.value(raw["miss_rate"], f"{where}.miss_rate", cv.number(0, 1, high_open=True))
    length = (
        ck.value(raw["miss_length"], f"{where}.miss_length", cv.duration())
        if "miss_length" in raw
        else 3 * units.SECOND
    )
    return BAD if BAD in (rate, length) else (rate, length)


def _dates(ck: Checker, table: Mapping[str, object], key: str) -> typing.Any:
    """``away`` (dates or inclusive ranges), ``from`` and ``until`` (dates), D-26."""
    out: dict[str, typing.Any] = {}
    bad = False
    if "away" in table:
        raw = table["away"]
        if not isinstance(raw, list | tuple):
            ck.error(
                f"{key}.away",
                'expected an array of dates or ranges, e.g. ["2020-09-16", '
                f'"2020-09-20..2020-09-22"], found {found(raw)}',
            )
            bad = True
        else:
            spans = [
                ck.value(v, f"{key}.away[{i}]", units.parse_date_span) for i, v in enumerate(raw)
            ]
            bad = BAD in spans
            out["away"] = tuple(sorted(s for s in spans if s is not BAD))
    for name, field in (("from", "from_date"), ("until", "until_date")):
        if name in table:
            span = ck.value(table[name], f"{key}.{name}", _one_date)
            if span is BAD:
                bad = True
            else:
                out[field] = span
    if "from_date" in out and "until_date" in out and out["until_date"] < out["from_date"]:
        ck.error(f"{key}.until", f"expected a date on or after from ({out['from_date']})")
        bad = True
    return BAD if bad else out


def _one_date(text: object) -> typing.Any:
    first, last = units.parse_date_span(text)
    if first != last:
        raise ValueError(f'expected one date "YYYY-MM-DD", found "{text}"')
    return first


def people(ck: Checker, raw: object) -> tuple[Person, ...]:
    """The ``[[person]]`` array: the valid people, each name once."""
    if not isinstance(raw, list | tuple):
        ck.error("person", f"expected an array of tables [[person]], found {found(raw)}")
        return ()
    household: list[Person] = []
    first_with: dict[str, int] = {}
    for i, entry in enumerate(raw):
        person = _person(ck, entry, f"person[{i}]")
        if person is BAD:
            continue
        if person.name in first_with:
            ck.error(
                f"person[{i}].name",
                f'expected a unique name, found "{person.name}", '
                f"already used by person[{first_with[person.name]}]",
            )
            continue
        first_with[person.name] = i
        household.append(person)
    if pair := same_key(p.name for p in household):
        ck.error(
            f"person[{first_with[pair[1]]}].name",
            f'expected a name of its own random stream, found "{pair[1]}", whose stream key '
            f'(a CRC32 of the name) is that of "{pair[0]}": the two would come and go alike; '
            "rename one",
        )
    return tuple(household)
