"""The top level of a scenario file: its own keys (name, start, duration...) and the sections,
assembled into one :class:`Scenario`."""

from __future__ import annotations

from collections.abc import Mapping

from minisim.model.config import Scenario
from minisim.scenario import calendars, records
from minisim.scenario import convert as cv
from minisim.scenario.checker import Checker
from minisim.scenario.learning import learning
from minisim.scenario.model import model
from minisim.scenario.people import people

__all__ = ["SECTIONS", "TOP_FIELDS", "scenario"]

TOP_FIELDS: dict[str, tuple[str, cv.Convert]] = {
    "name": ("name", cv.name),
    "description": ("description", cv.text),
    "start": ("start", cv.start),
    "duration": ("duration_ms", cv.duration()),
    "timezone": ("timezone", cv.timezone),
    "start_day": ("start_day", cv.choice(("fixed", "by_seed"))),
}
SECTIONS = ("model", "learning", "learners", "person", "perception", "metrics", "trace")


def scenario(ck: Checker, raw: Mapping[str, object], default_name: str) -> Scenario:
    """The scenario in the (merged, overridden) document ``raw``; problems go to ``ck``."""
    # "extends" is resolved before checking; listed so that a misspelling of it is suggested.
    changes = ck.fields(raw, "", TOP_FIELDS, extra=(*SECTIONS, "extends"))
    bad_duration = "duration" in raw and "duration_ms" not in changes
    changes.setdefault("name", default_name)
    changes["model"] = model(ck, ck.section(raw, "model", ""))
    changes["learning"] = learning(
        ck, ck.section(raw, "learning", ""), ck.section(raw, "learners", "")
    )
    if "person" in raw:
        changes["people"] = people(ck, raw["person"])
    changes["perception"] = records.perception(ck, ck.section(raw, "perception", ""))
    metrics_table = ck.section(raw, "metrics", "")
    changes["metrics"], window_ok = records.metrics(ck, metrics_table)
    changes["trace"] = records.trace(ck, ck.section(raw, "trace", ""))
    built = Scenario(**changes)
    if not bad_duration and window_ok:
        records.check_window(ck, "window" in metrics_table, built)
    bad_start = "start" in raw and "start" not in changes
    bad_zone = "timezone" in raw and "timezone" not in changes
    if not (bad_duration or bad_start or bad_zone):  # the run's span is known: expand the calendars
        built = calendars.check(ck, built)
    return built
