"""``minisim schedule``: a household's presence before any run, so a user sees the routine they
wrote — who is home when, day by day, as a table and as a picture.

The presence is drawn exactly as a run draws it (each person's own stream of the run's seed,
:class:`minisim.rng.Streams`): the schedule of ``--seed N`` is the household ``minisim run
--seed N`` meets. The robot plays no part in it (a person's life never depends on the robot).
"""

from __future__ import annotations

import datetime as dt
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

from minisim.household.people import intervals
from minisim.model.config import DAY, Scenario
from minisim.rng import Streams

if TYPE_CHECKING:
    from matplotlib.figure import Figure

Spans = list[tuple[dt.datetime, dt.datetime]]


def presence(scenario: Scenario, seed: int, days: int) -> dict[str, Spans]:
    """Per person, the wall-clock spans they are home during the first ``days`` days (of the
    household ``seed`` gives: its start day too, D-30)."""
    from minisim.model.config import for_seed

    scenario = for_seed(scenario, seed)
    streams = Streams(seed)
    start = scenario.start
    out: dict[str, Spans] = {}
    end = days * DAY
    for person in scenario.people:
        spans = intervals(person, streams.person(person.name), start, end)
        out[person.name] = [  # a visit still running at the end is cut there, as a run ends
            (start + dt.timedelta(milliseconds=a), start + dt.timedelta(milliseconds=min(b, end)))
            for a, b in spans
            if a < end
        ]
    return out


def dates(scenario: Scenario, days: int) -> list[dt.date]:
    """The calendar dates the first ``days`` days of the run touch."""
    first = scenario.start.date()
    end = scenario.start + dt.timedelta(days=days)
    last = (end - dt.timedelta(microseconds=1)).date()
    return [first + dt.timedelta(days=k) for k in range((last - first).days + 1)]


def on_date(spans: Spans, day: dt.date) -> list[tuple[dt.datetime, dt.datetime]]:
    """The parts of ``spans`` that fall on ``day`` (midnight to midnight)."""
    lo = dt.datetime.combine(day, dt.time())
    hi = lo + dt.timedelta(days=1)
    return [(max(a, lo), min(b, hi)) for a, b in spans if a < hi and b > lo]


def _hhmm(t: dt.datetime, day: dt.date) -> str:
    return "24:00" if t.date() > day else t.strftime("%H:%M")


def away_dates(scenario: Scenario, days: int) -> dict[str, set[dt.date]]:
    """Per person, the dates of the first ``days`` days they are not home at all (``away``,
    before ``from`` or after ``until``, their calendar's all-day events: D-26, D-29)."""
    from minisim.household import calendar

    all_dates = dates(scenario, days)
    end = scenario.start + dt.timedelta(days=days)
    out: dict[str, set[dt.date]] = {}
    for person in scenario.people:
        spans = list(person.away)
        if person.calendar is not None:
            spans += calendar.expand(person.calendar, scenario.start, end).away
        out[person.name] = {
            day
            for day in all_dates
            if any(a <= day <= b for a, b in spans)
            or (person.from_date is not None and day < person.from_date)
            or (person.until_date is not None and day > person.until_date)
        }
    return out


def rows(scenario: Scenario, found: Mapping[str, Spans], days: int) -> list[list[str]]:
    """The table: one row per date, a column per person with the times they are home ("away":
    not home at all that day, D-26). A date the schedule ends on before midnight says so."""
    out = []
    away = away_dates(scenario, days)
    end = scenario.start + dt.timedelta(days=days)
    for day in dates(scenario, days):
        label = day.strftime("%a %Y-%m-%d")
        if day == end.date() and end.time() != dt.time():
            label += f" (to {end:%H:%M})"
        row = [label]
        for name in found:
            parts = on_date(found[name], day)
            shown = ", ".join(f"{_hhmm(a, day)}–{_hhmm(b, day)}" for a, b in parts)
            row.append(shown or ("away" if day in away.get(name, ()) else "–"))
        out.append(row)
    return out


def hours_home(found: Mapping[str, Spans]) -> dict[str, float]:
    """Per person, the hours home over the whole schedule."""
    return {n: sum((b - a).total_seconds() for a, b in s) / 3600 for n, s in found.items()}


def figure(scenario: Scenario, found: Mapping[str, Spans], days: int, seed: int) -> Figure:
    """One row per person per date: a bar wherever the person is home."""
    from matplotlib.figure import Figure

    from minisim.report.style import OTHER

    names: Sequence[str] = list(found)
    all_dates = dates(scenario, days)
    height = 0.8 / max(len(names), 1)
    fig = Figure(figsize=(10, 0.9 + 0.45 * len(all_dates) * max(len(names), 1) ** 0.5))
    ax = fig.add_subplot()
    palette = ["#4c72b0", "#c44e52", "#55a868", "#8172b2", "#ccb974", "#64b5cd", OTHER]
    for k, name in enumerate(names):
        colour = palette[k % len(palette)]
        for i, day in enumerate(all_dates):
            bars = [
                (
                    (a - dt.datetime.combine(day, dt.time())).total_seconds() / 3600,
                    (b - a).total_seconds() / 3600,
                )
                for a, b in on_date(found[name], day)
            ]
            y = i + k * height - 0.4
            ax.broken_barh(bars, (y, height * 0.9), color=colour, label=name if i == 0 else None)
    _shade_perception(ax, scenario, len(all_dates))
    run_start = scenario.start
    run_end = run_start + dt.timedelta(days=days)
    for t, label in ((run_start, "run starts"), (run_end, "ends")):
        i = (t.date() - all_dates[0]).days
        x = t.hour + t.minute / 60
        ax.plot([x, x], [i - 0.45, i + 0.45], color="black", lw=1.5)
        ax.annotate(label, (x, i - 0.45), fontsize=7, ha="left", va="bottom")
    ax.set_yticks(range(len(all_dates)), [d.strftime("%a %d %b") for d in all_dates])
    ax.invert_yaxis()
    ax.set_xlim(0, 24)
    ax.set_xticks(range(0, 25, 3), [f"{h:02d}:00" for h in range(0, 25, 3)])
    ax.grid(axis="x", alpha=0.3)
    ax.set_xlabel("time of day")
    ax.legend(fontsize=8, loc="upper right", bbox_to_anchor=(1.0, 1.12), ncols=len(names) or 1)
    fig.suptitle(f"{scenario.name or 'scenario'}: who is home, seed {seed}", fontsize=11, x=0.3)
    fig.tight_layout()
    return fig


def _shade_perception(ax, scenario: Scenario, n_dates: int) -> None:
    """Shade the hours the person detector misses people more than usual (``by_time``)."""
    user = scenario.perception.user
    labelled = False
    for w in user.by_time:
        if w.miss_rate <= user.miss_rate:
            continue
        start_h, end_h = w.start_ms / 3_600_000, w.end_ms / 3_600_000
        spans = [(start_h, min(end_h, 24.0))] + ([(0.0, end_h - 24.0)] if end_h > 24 else [])
        for a, b in spans:
            ax.axvspan(
                a,
                b,
                color="#999999",
                alpha=0.18,
                lw=0,
                label=None if labelled else f"detector misses {w.miss_rate:.0%} of presence",
            )
            labelled = True
    if user.miss_rate > 0:
        # "elsewhere" only beside shaded hours: alone it read as a sentence cut off
        where = "elsewhere the" if labelled else "the person"
        ax.text(  # above the axes, left, where no bar or legend is
            0.0,
            1.02,
            f"{where} detector misses {user.miss_rate:.0%} of presence",
            transform=ax.transAxes,
            va="bottom",
            fontsize=7,
            color="#555555",
        )
