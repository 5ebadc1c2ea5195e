"""Value converters: a raw TOML value in, a config value out, or ``ValueError`` saying what was
expected. Shared by every section; the distributions of D-5 are here since several sections use
them (behaviour lengths, stay lengths)."""

from __future__ import annotations

import datetime as dt
import math
import typing
from collections.abc import Mapping, Sequence

from minisim import units
from minisim.model.config import Exponential, Fixed, LogNormal, Uniform
from minisim.model.distributions import Distribution
from minisim.scenario.checker import BAD, Checker, Convert, Invalid, alternatives, found, suggest

__all__ = [
    "DISTRIBUTIONS",
    "Convert",
    "alpha",
    "at",
    "boolean",
    "choice",
    "distribution",
    "duration",
    "mapped",
    "name",
    "names",
    "number",
    "options",
    "span",
    "start",
    "text",
    "whole",
]


def options(cls: type, field: str) -> tuple[str, ...]:
    """The choices of a ``Literal`` field of a config record (so they live only in config)."""
    return typing.get_args(typing.get_type_hints(cls)[field])


#: Bounds on what a scenario may ask for, and why (scenarios/README.md, "Bounds").
#: Numbers: the drive clock keeps its variables in 64-bit fixed point (10⁻⁶ units), and a Q
#: value or rate beyond a billion is no model of a robot: |x| <= MAX_MAGNITUDE.
MAX_MAGNITUDE = 1e9
#: And no nonzero number below 10⁻⁹ in magnitude: nothing the model means is that small (the
#: clock resolves 10⁻⁶), and a reciprocal of one is a mean time beyond any float (a miss rate
#: of 1e-320 made the sensor's mean gap between bursts infinite). 0 is always 0.
MIN_MAGNITUDE = 1e-9
#: Durations: at most 10 years of simulated time (and a trace's nanosecond timestamps must hold
#: the start plus the duration).
MAX_DURATION_MS = 3650 * 24 * 3600 * 1000
#: Dates: the trace's timestamps are nanoseconds since 1970 (unsigned 64 bits).
FIRST_YEAR, LAST_YEAR = 1970, 2200


def number(
    low: float | None = None,
    high: float | None = None,
    *,
    low_open: bool = False,
    high_open: bool = False,
) -> Convert:
    """A finite number, optionally within bounds (open or closed at either end)."""
    if low is not None and high is not None:
        shown = f" in {'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
    elif low is not None:
        shown = f" {'>' if low_open else '>='} {low:g}"
    elif high is not None:
        shown = f" {'<' if high_open else '<='} {high:g}"
    else:
        shown = ""

    def convert(raw: object) -> float:
        if isinstance(raw, int) and not isinstance(raw, bool) and abs(raw) > MAX_MAGNITUDE:
            digits = len(str(abs(raw)))
            raise ValueError(
                f"expected a number{shown} of magnitude at most {MAX_MAGNITUDE:g}, found an "
                f"integer of {digits} digits"
            )
        if isinstance(raw, bool) or not isinstance(raw, int | float) or not math.isfinite(raw):
            raise ValueError(f"expected a finite number{shown}, found {found(raw)}")
        if abs(raw) > MAX_MAGNITUDE:
            raise ValueError(
                f"expected a number{shown} of magnitude at most {MAX_MAGNITUDE:g} (the drive "
                f"clock's fixed point and the learners' tables hold no more), found {raw!r}"
            )
        if raw != 0 and abs(raw) < MIN_MAGNITUDE:
            raise ValueError(
                f"expected a number{shown}: 0, or of magnitude at least {MIN_MAGNITUDE:g} (the "
                f"model resolves no less, and its reciprocal would overflow), found {raw!r}"
            )
        below = low is not None and (raw < low or (low_open and raw == low))
        above = high is not None and (raw > high or (high_open and raw == high))
        if below or above:
            hint = ""
            if low == 0 and high == 1 and 1 <= raw <= 100:  # a percentage for a fraction
                hint = f" (a fraction: did you mean {raw / 100:g}?)"
            raise ValueError(f"expected a number{shown}, found {raw!r}{hint}")
        return float(raw)

    return convert


def whole(minimum: int, maximum: int | None = None) -> Convert:
    """An integer >= ``minimum`` (and <= ``maximum``; never a boolean)."""
    shown = f">= {minimum}" + (f" and <= {maximum}" if maximum is not None else "")

    def convert(raw: object) -> int:
        bad = isinstance(raw, bool) or not isinstance(raw, int) or raw < minimum
        if bad or (maximum is not None and raw > maximum):
            raise ValueError(f"expected a whole number {shown}, found {found(raw)}")
        return raw

    return convert


def boolean(raw: object) -> bool:
    if not isinstance(raw, bool):
        raise ValueError(f"expected true or false, found {found(raw)}")
    return raw


def text(raw: object) -> str:
    if not isinstance(raw, str):
        raise ValueError(f"expected a string, found {found(raw)}")
    return raw


def name(raw: object) -> str:
    """A non-empty name without control characters (they garble a terminal, a file name and
    the trace)."""
    if not isinstance(raw, str) or not raw.strip():
        raise ValueError(f"expected a non-empty string, found {found(raw)}")
    if any(ord(c) < 0x20 or ord(c) == 0x7F for c in raw):
        raise ValueError(f"expected a name without control characters, found {raw!r}")
    return raw


def person_name(raw: object) -> str:
    """A person's name (:func:`name`), which also names a field of the trace's messages:
    no backslash or double quote either."""
    text = name(raw)
    if "\\" in text or '"' in text:
        raise ValueError(
            f"expected a name without backslashes or double quotes (it names a field of the "
            f"trace's presence messages), found {text!r}"
        )
    return text


def choice(choices: Sequence[str]) -> Convert:
    """One of ``choices``, with a did-you-mean for a near miss."""

    def convert(raw: object) -> str:
        if isinstance(raw, str) and raw in choices:
            return raw
        raise ValueError(
            f"expected {alternatives(choices)}, found {found(raw)}{suggest(raw, choices)}"
        )

    return convert


def mapped(meanings: Mapping[str, object]) -> Convert:
    """One of the names in ``meanings``, converted to what it means (a did-you-mean for a near
    miss): a legacy key kept as a name for values of a newer one."""
    names = list(meanings)
    pick = choice(names)

    def convert(raw: object) -> object:
        return meanings[pick(raw)]

    return convert


def duration(*, positive: bool = True, minimum_ms: int = 0) -> Convert:
    """A duration in ms, at most :data:`MAX_DURATION_MS`; ``positive`` where a length is needed
    (a zero-length tick, failure or burst would stall the simulation or divide by zero);
    ``minimum_ms`` where a shorter period would flood the trace."""

    def convert(raw: object) -> int:
        ms = units.parse_duration(raw)
        if positive and ms <= 0:
            raise ValueError(f"expected a duration > 0, found {found(raw)}")
        if ms < minimum_ms:
            shortest = units.format_duration(minimum_ms)
            raise ValueError(f"expected a duration of at least {shortest}, found {found(raw)}")
        if ms > MAX_DURATION_MS:
            raise ValueError(
                f"expected a duration of at most 3650 days (10 years), found {found(raw)}"
            )
        return ms

    return convert


def names(vocabulary: Sequence[str], what: str) -> Convert:
    """An array of distinct names from ``vocabulary`` (a subset, in the file's order)."""

    def convert(raw: object) -> tuple[str, ...]:
        if not isinstance(raw, list | tuple):
            raise ValueError(
                f"expected an array of {what} names ({alternatives(vocabulary)}), "
                f"found {found(raw)}"
            )
        seen: list[str] = []
        for i, item in enumerate(raw):
            if not isinstance(item, str) or item not in vocabulary:
                raise Invalid(
                    f"expected a {what}: {alternatives(vocabulary)}; "
                    f"found {found(item)}{suggest(item, vocabulary)}",
                    at=f"[{i}]",
                )
            if item in seen:
                raise Invalid(f'{what} "{item}" is listed twice', at=f"[{i}]")
            seen.append(item)
        return tuple(seen)

    return convert


def span(raw: object) -> tuple[float, float]:
    """A range ``[low, high]`` of two numbers, ``low < high``."""
    if not isinstance(raw, list | tuple) or len(raw) != 2:
        raise ValueError(f"expected [low, high], an array of two numbers, found {found(raw)}")
    low, high = (at(f"[{i}]", number(), value) for i, value in enumerate(raw))
    if low >= high:
        raise ValueError(f"expected low < high, found [{low:g}, {high:g}]")
    return low, high


def at(where: str, convert: Convert, raw: object) -> typing.Any:
    """``convert(raw)`` with any error located at ``where`` inside the enclosing value."""
    try:
        return convert(raw)
    except Invalid as err:
        raise Invalid(str(err), where + err.at) from None
    except ValueError as err:
        raise Invalid(str(err), where) from None


def alpha(raw: object) -> float | None:
    """A step size: ``"1/n"`` (None, D-10: the step size 1/n(s,a)) or a number in (0, 1]."""
    if raw == "1/n":
        return None
    if isinstance(raw, bool) or not isinstance(raw, int | float) or not 0 < raw <= 1:
        raise ValueError(f'expected "1/n" or a number in (0, 1], found {found(raw)}')
    return float(raw)


def timezone(raw: object) -> str:
    """An IANA time zone name (D-29), e.g. "Europe/Madrid"."""
    from minisim.household.calendar import zone

    if not isinstance(raw, str) or not raw.strip():
        raise ValueError(
            f'expected an IANA time zone name such as "Europe/Madrid", found {found(raw)}'
        )
    zone(raw)
    return raw


def start(raw: object) -> dt.datetime:
    """A local date-time (a TOML one, or an ISO string); a date alone means midnight."""
    if isinstance(raw, str):
        try:
            raw = dt.datetime.fromisoformat(raw)
        except ValueError:
            raise ValueError(
                f"expected a local date-time such as 2020-09-14T08:00, found {found(raw)}"
            ) from None
    if isinstance(raw, dt.date | dt.datetime) and not FIRST_YEAR <= raw.year <= LAST_YEAR:
        raise ValueError(
            f"expected a date in {FIRST_YEAR}..{LAST_YEAR} (the trace's timestamps count "
            f"nanoseconds from 1970), found {raw.isoformat()}"
        )
    if isinstance(raw, dt.datetime):
        if raw.tzinfo is not None:
            raise ValueError(
                f"expected a local date-time without a time zone (simulated clock time), "
                f"found {raw.isoformat()}"
            )
        return raw
    if isinstance(raw, dt.date):
        return dt.datetime.combine(raw, dt.time())
    raise ValueError(f"expected a local date-time such as 2020-09-14T08:00, found {found(raw)}")


# --------------------------------------------------------------------------------------------
# Distributions (D-5): behaviour lengths, stay lengths.

DISTRIBUTIONS: dict[str, tuple[type, dict[str, tuple[str, Convert]]]] = {
    "fixed": (Fixed, {"value": ("value_ms", duration())}),
    "uniform": (
        Uniform,
        {"low": ("low_ms", duration(positive=False)), "high": ("high_ms", duration())},
    ),
    "lognormal": (
        LogNormal,
        # sigma above 5 makes a typical behaviour last e^(5·2) ≈ 22,000 times its median.
        {"median": ("median_ms", duration()), "sigma": ("sigma", number(0, 5))},
    ),
    "exponential": (Exponential, {"mean": ("mean_ms", duration())}),
}


def _bare_duration(raw: object) -> Fixed:
    try:
        return Fixed(value_ms=duration()(raw))
    except ValueError as err:
        raise ValueError(
            f'{err}; or a distribution table such as {{ dist = "uniform", low = "20s", '
            f'high = "60s" }} (dist: {", ".join(DISTRIBUTIONS)})'
        ) from None


def distribution(ck: Checker, raw: object, key: str) -> Distribution:
    """A distribution table, or a bare duration meaning a fixed length; :data:`BAD` if wrong."""
    if not isinstance(raw, dict):
        return ck.value(raw, key, _bare_duration)
    if "dist" not in raw:
        ck.error(key, f"missing dist: {alternatives(DISTRIBUTIONS)}")
        return BAD
    kind = ck.value(raw["dist"], f"{key}.dist", choice(list(DISTRIBUTIONS)))
    if kind is BAD:
        return BAD
    cls, spec = DISTRIBUTIONS[kind]
    changes = ck.fields(raw, key, spec, extra=("dist",))
    missing = [n for n in spec if n not in raw]
    if missing:
        needs = ", ".join(spec)
        ck.error(key, f"a {kind} distribution needs {needs}; missing {', '.join(missing)}")
    if missing or len(changes) < len(spec):
        return BAD
    if kind == "uniform" and changes["low_ms"] > changes["high_ms"]:
        ck.error(
            f"{key}.low",
            f"expected low <= high, found low {units.format_duration(changes['low_ms'])} > "
            f"high {units.format_duration(changes['high_ms'])}",
        )
        return BAD
    return cls(**changes)
