"""A run's picture: what ``minisim plot`` draws, read from the run's summary or its trace.

Kept apart from the drawing (:mod:`minisim.report.run_plot`) because reading is its own job,
with its own failures: every input is checked and a bad one refused with a located message
(:class:`PlotError`) before matplotlib is imported. Both sources give the same per-hour series
(:mod:`minisim.measure.hourly`): a summary carries them under ``hourly``; a trace is binned here
from its public topics (``traces/README.md``), read defensively so that a trace with more or
merged topics still plots.

:func:`load` tells a summary JSON from an MCAP trace by its first bytes and hands it to
:func:`from_summary` or :func:`from_trace`; each returns a :class:`Picture`.
"""

from __future__ import annotations

import json
import math
from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import Any

import attrs
import numpy as np
import orjson

from minisim.measure import hourly
from minisim.model.spaces import BEHAVIOURS, PAPER_POLICY, STATE_LABELS
from minisim.runner import outputs
from minisim.textfile import missing

#: The trace's wellbeing is read on this grid (its drives are exact between messages).
TRACE_SAMPLE_MS = 60_000
#: A state whose greedy behaviour is not unique, in :attr:`Picture.policies`.
TIE = "tie"


class PlotError(Exception):
    """A source that cannot be plotted: the message names the file and what is wrong."""


@attrs.frozen
class Picture:
    """What the figure shows, whichever source it came from.

    ``robots``: per robot (``robot`` in shared mode, each learner's in twins mode), its
    per-hour series in the summary's ``hourly`` layout; ``policies``: per learner, state label
    -> greedy behaviour or ``"tie"``; ``acting``: the shared robot's acting learner, if known;
    ``gaps``: the spans (s since the start) of a trace's damaged chunks, not read, and
    ``warning``: one line on them ("" when nothing was damaged).
    """

    source: str
    scenario: str
    seed: str
    mode: str
    end_s: float
    interrupted: bool
    robots: Mapping[str, Mapping[str, Any]]
    policies: Mapping[str, Mapping[str, str]]
    paper: Mapping[str, str]
    acting: str | None = None
    gaps: tuple[tuple[float, float], ...] = ()
    warning: str = ""


def load(path: Path) -> Picture:
    """The picture of a summary JSON or an MCAP trace (told apart by their first bytes)."""
    path = Path(path)
    if path.is_dir():
        raise PlotError(f"{path}: a folder; plot takes a run's summary (.json) or trace (.mcap)")
    if not path.exists():
        raise PlotError(f"{path}: {missing(path)}")
    if not path.is_file():
        raise PlotError(f"{path}: not a regular file; plot takes a summary or a trace")
    try:
        with path.open("rb") as f:
            head = f.read(len(outputs.MCAP_MAGIC))
    except OSError as exc:
        raise PlotError(f"{path}: cannot read it: {exc.strerror}") from None
    if head == outputs.MCAP_MAGIC:
        return from_trace(path)
    if not head:
        raise PlotError(
            f"{path}: an empty file; plot takes a run's summary (.json) or trace (.mcap)"
        )
    try:
        data = json.loads(path.read_bytes())
    except (UnicodeDecodeError, RecursionError):
        raise PlotError(f"{path}: neither a summary JSON nor an MCAP trace") from None
    except json.JSONDecodeError as exc:
        raise PlotError(
            f"{path}: line {exc.lineno} column {exc.colno}: not JSON ({exc.msg}); plot takes a "
            "run's summary (.json) or trace (.mcap)"
        ) from None
    except OSError as exc:
        raise PlotError(f"{path}: cannot read it: {exc.strerror}") from None
    return from_summary(data, str(path))


def _need(cond: bool, where: str, what: str) -> None:
    if not cond:
        raise PlotError(f"{where}: {what}")


def _is_number(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _series(value: object, n: int | None, where: str, *, nullable: bool = True) -> list:
    """A list of finite numbers (or nulls), of length ``n`` when given."""
    _need(isinstance(value, list), where, "expected a list of numbers")
    assert isinstance(value, list)
    _need(
        n is None or len(value) == n, where, f"expected {n} values (one per hour), not {len(value)}"
    )
    for i, x in enumerate(value):
        ok = _is_number(x) or (nullable and x is None)
        _need(ok, f"{where}[{i}]", "expected a number" + (" or null" if nullable else ""))
    return value


def _check_hourly(h: object, where: str) -> dict[str, Any]:
    """The summary's ``hourly`` entry, every list checked against the hour count."""
    _need(isinstance(h, dict), where, "expected an object of per-hour series")
    assert isinstance(h, dict)
    bin_s = h.get("bin_seconds")
    _need(_is_number(bin_s) and bin_s > 0, f"{where}.bin_seconds", "expected a positive number")
    w = h.get("wellbeing")
    _need(isinstance(w, dict), f"{where}.wellbeing", "expected {mean, min, max}")
    assert isinstance(w, dict)
    mean = _series(w.get("mean"), None, f"{where}.wellbeing.mean")
    n = len(mean)
    _need(n > 0, f"{where}.wellbeing.mean", "no hours")
    for key in ("min", "max"):
        _series(w.get(key), n, f"{where}.wellbeing.{key}")
    b = h.get("behaviours")
    _need(isinstance(b, dict), f"{where}.behaviours", "expected an object per behaviour")
    assert isinstance(b, dict)
    for name in BEHAVIOURS:
        _need(name in b, f"{where}.behaviours", f"no {name!r}")
        _series(b[name], n, f"{where}.behaviours.{name}", nullable=False)
    _series(h.get("failures"), n, f"{where}.failures", nullable=False)
    temps = h.get("temperature")
    _need(isinstance(temps, dict), f"{where}.temperature", "expected an object per learner")
    assert isinstance(temps, dict)
    for lid, values in temps.items():
        _series(values, n, f"{where}.temperature.{lid}")
    return h


def _policy(entry: Mapping[str, Any], where: str) -> dict[str, str]:
    table = entry.get("policy")
    _need(isinstance(table, dict), f"{where}.policy", "expected the 16 states' behaviours")
    assert isinstance(table, dict)
    tied = entry.get("tied_states", [])
    _need(isinstance(tied, list), f"{where}.tied_states", "expected a list of states")
    out = {}
    for state in STATE_LABELS:
        action = table.get(state)
        _need(action in BEHAVIOURS, f"{where}.policy", f"no behaviour for state {state!r}")
        out[state] = TIE if state in tied else action
    return out


def from_summary(data: object, where: str) -> Picture:
    """The picture of a summary dict (``where``: its file, for the messages)."""
    _need(isinstance(data, dict), where, "not a summary of minisim run (not a JSON object)")
    assert isinstance(data, dict)
    missing = [k for k in ("scenario", "seed", "mode", "learners") if k not in data]
    _need(not missing, where, f"not a summary of minisim run (no {', '.join(missing)})")
    mode = data["mode"]
    _need(mode in ("shared", "twins"), f"{where}: mode", f"expected shared or twins, got {mode!r}")
    learners = data["learners"]
    _need(isinstance(learners, dict) and bool(learners), f"{where}: learners", "no learners")
    old = "no per-hour series (written by an older minisim? run it again)"
    robots: dict[str, Any] = {}
    if mode == "shared":
        _need("hourly" in data, where, old)
        robots["robot"] = _check_hourly(data["hourly"], f"{where}: hourly")
    else:
        for lid, entry in learners.items():
            _need(isinstance(entry, dict), f"{where}: learners.{lid}", "expected an object")
            _need("hourly" in entry, f"{where}: learners.{lid}", old)
            robots[lid] = _check_hourly(entry["hourly"], f"{where}: learners.{lid}.hourly")
    hours = {len(h["wellbeing"]["mean"]) for h in robots.values()}
    _need(len(hours) == 1, f"{where}: hourly", "the robots' series cover different hours")
    policies = {
        lid: _policy(entry, f"{where}: learners.{lid}")
        for lid, entry in learners.items()
        if isinstance(entry, dict)
    }
    first = next(iter(robots.values()))
    end_s = data.get("sim_seconds")
    span = first["bin_seconds"] * hours.pop()  # the hourly series end with the run
    if not (_is_number(end_s) and end_s > 0):
        end_s = span
    _need(
        end_s <= span,
        f"{where}: sim_seconds",
        f"expected at most the {span:g} s its hourly series cover, found {end_s:g}",
    )
    acting = data.get("acting") if mode == "shared" else None
    return Picture(
        source=Path(where).name,
        scenario=str(data["scenario"]),
        seed=str(data["seed"]),
        mode=mode,
        end_s=float(end_s),
        interrupted=data.get("interrupted") is True,
        robots=robots,
        policies=policies,
        paper={s: BEHAVIOURS[a] for s, a in zip(STATE_LABELS, PAPER_POLICY, strict=True)},
        acting=acting if isinstance(acting, str) else None,
    )


def _learner_of(topic: str, what: str) -> str | None:
    """``/learner/<id>/<what>`` -> id."""
    parts = topic.split("/")
    if len(parts) == 4 and parts[0] == "" and parts[1] == "learner" and parts[3] == what:
        return parts[2]
    return None


def _step_temperatures(topic: str, m: Mapping[str, Any]) -> Iterator[tuple[str, object]]:
    """(learner, temperature) pairs of a step message: one per ``/learner/<id>/step`` message,
    or one per learner entry of a message that holds every learner's update."""
    lid = _learner_of(topic, "step")
    if lid is not None:
        yield lid, m.get("temperature")
        return
    for key, value in m.items():
        if isinstance(value, dict) and "temperature" in value:
            # ``/learners/step``: one object per learner, by its id.
            if isinstance(key, str):
                yield key, value["temperature"]
            continue
        if isinstance(value, dict):
            items: Iterable[tuple[object, object]] = value.items()
        elif isinstance(value, list):
            items = enumerate(value)
        else:
            continue
        for key, entry in items:
            if isinstance(entry, dict) and "temperature" in entry:
                name = entry.get("learner", entry.get("id", key))
                if isinstance(name, str):
                    yield name, entry["temperature"]


def _greedy_or_tie(row: Mapping[str, Any]) -> str | None:
    values = [row[b] for b in BEHAVIOURS if _is_number(row.get(b))]
    greedy = row.get("greedy")
    if len(values) == len(BEHAVIOURS) and values.count(max(values)) > 1:
        return TIE
    return greedy if greedy in BEHAVIOURS else None


def _outside_gaps(grid: np.ndarray, t: list[int], gaps: tuple[tuple[float, float], ...]):
    """The sample times of ``grid`` whose wellbeing the drive points read hold exactly: those
    between two points with no damaged chunk's span (``gaps``, in s) between them."""
    if not gaps:
        return grid
    points = np.asarray(t, dtype=float)
    i = np.searchsorted(points, grid)
    lo = np.where(i > 0, points[np.maximum(i - 1, 0)], -np.inf)
    hi = np.where(i < len(points), points[np.minimum(i, len(points) - 1)], np.inf)
    keep = np.ones(len(grid), dtype=bool)
    for start_s, end_s in gaps:
        keep &= (start_s * 1000 >= hi) | (end_s * 1000 <= lo)
    return grid[keep | (hi == grid)]  # a sample on a point is exact


class _Steps:
    """One robot's real steps, as columns (what :func:`minisim.measure.hourly.series` takes)."""

    def __init__(self) -> None:
        self.end_ms: list[int] = []
        self.duration_ms: list[int] = []
        self.action: list[int] = []
        self.outcome: list[str] = []

    def add(self, t_ms: int, m: Mapping[str, Any]) -> None:
        """A ``/behaviour`` message: the behaviour that ended at its instant (its ``ended``
        object; a message with no end, or one lacking a field, adds nothing). Traces of before
        the merged ``/behaviour`` topic had separate end messages (``event = "end"``)."""
        if "ended" in m:
            m = m["ended"]
            if not isinstance(m, dict):
                return
            m = {**m, "event": "end"}
        outcome = m.get("outcome")
        if m.get("event", "end") != "end" or outcome not in ("success", *hourly.FAILED_OUTCOMES):
            return
        action = m.get("behaviour")
        if not (isinstance(action, int) and 0 <= action < len(BEHAVIOURS)):
            action = (
                BEHAVIOURS.index(m["behaviour_name"])
                if m.get("behaviour_name") in (BEHAVIOURS)
                else None
            )
        duration = m.get("duration_s")
        if action is None or not _is_number(duration):
            return
        self.end_ms.append(t_ms)
        self.duration_ms.append(round(duration * 1000))
        self.action.append(action)
        self.outcome.append(outcome)


def from_trace(path: Path) -> Picture:
    """The picture of an MCAP trace of ``minisim run``, binned from its topics. A damaged
    chunk is skipped (:mod:`minisim.trace.reading`): its span is one of :attr:`Picture.gaps`
    and :attr:`Picture.warning` says what was lost."""
    from minisim.trace.reading import Trace, TraceError

    try:
        with Trace(path) as trace:
            stats = trace.statistics
            # In the order the run registered them (robots and learners as the run lists them),
            # so the panels come in the same order every time.
            topics = list(dict.fromkeys(trace.channels[c].topic for c in sorted(trace.channels)))
            meta = trace.metadata.get("minisim", {})
            mode = meta.get("mode", "shared" if "/drives" in topics else "twins")
            learners = sorted(
                {x for t in topics for x in (_learner_of(t, "step"), _learner_of(t, "qtable")) if x}
            )
            if mode == "shared":
                prefixes = {"robot": ""} if "/drives" in topics else {}
            else:
                prefixes = {
                    t.split("/")[1]: f"/{t.split('/')[1]}"
                    for t in topics
                    if t.count("/") == 2
                    and t.endswith("/drives")
                    and (not learners or t.split("/")[1] in learners)
                }
            if not prefixes:
                raise PlotError(f"{path}: no drives topic: not a trace of minisim run")
            t0 = trace.t0_ns
            end_ms = max(1, (stats.message_end_time - t0) // 1_000_000)
            of_topic = {f"{p}/drives": (r, "drives") for r, p in prefixes.items()}
            of_topic.update({f"{p}/behaviour": (r, "behaviour") for r, p in prefixes.items()})
            steps_topics = [t for t in topics if t.endswith("/step") and "learner" in t]
            qtable_topics = [t for t in topics if _learner_of(t, "qtable")]
            wellbeing: dict[str, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
            steps: dict[str, _Steps] = defaultdict(_Steps)
            temps: dict[str, tuple[list[int], list[float | None]]] = defaultdict(lambda: ([], []))
            tables: dict[str, list] = {_learner_of(t, "qtable") or "": [] for t in qtable_topics}
            # the shared robot's acting learner: named by every hourly learner message
            hourly_learners = ["/learners/hour"] if mode == "shared" else []
            acting = None
            wanted = [*of_topic, *steps_topics, *qtable_topics, *hourly_learners]
            for channel, message in trace.messages(topics=wanted):
                try:
                    m = orjson.loads(message.data)
                except orjson.JSONDecodeError:
                    continue
                if not isinstance(m, dict):
                    continue
                t_ms = (message.log_time - t0) // 1_000_000
                topic = channel.topic
                robot, kind = of_topic.get(topic, (None, None))
                if kind == "drives" and _is_number(m.get("wellbeing")):
                    wellbeing[robot][0].append(t_ms)
                    wellbeing[robot][1].append(m["wellbeing"])
                elif kind == "behaviour":
                    steps[robot].add(t_ms, m)
                elif topic in qtable_topics and isinstance(m.get("rows"), list):
                    tables[_learner_of(topic, "qtable") or ""] = m["rows"]
                elif topic == "/learners/hour":
                    learner = m.get("learner")
                    acting = acting or (learner if isinstance(learner, str) else None)
                elif topic in steps_topics:
                    for lid, temp in _step_temperatures(topic, m):
                        temps[lid][0].append(t_ms)
                        temps[lid][1].append(temp if _is_number(temp) and temp > 0 else None)
            warning = trace.warning()
            gaps = tuple(
                ((d.start_ns - t0) / 1e9, (d.end_ns - t0) / 1e9)
                for d in trace.damage
                if d.start_ns is not None and d.end_ns is not None
            )
    except TraceError as exc:
        raise PlotError(str(exc)) from None
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise PlotError(
            f"{path}: cannot read the trace ({exc}); if its run was killed, `minisim recover` "
            "salvages the .part it left"
        ) from None
    robots = {}
    for robot in prefixes:
        t, w = wellbeing.get(robot, ([], []))
        if not t:
            lost = f" ({warning})" if warning else ""
            raise PlotError(f"{path}: no wellbeing on {prefixes[robot]}/drives{lost}")
        grid = _outside_gaps(np.arange(0, end_ms, TRACE_SAMPLE_MS), t, gaps)
        st = steps[robot]
        own = {lid: v for lid, v in temps.items() if mode == "shared" or lid == robot}
        robots[robot] = hourly.series(
            sample_t_ms=grid.tolist(),
            sample_wellbeing=np.interp(grid, t, w).tolist(),
            step_end_ms=st.end_ms,
            step_duration_ms=st.duration_ms,
            step_action=st.action,
            step_outcome=st.outcome,
            temperatures=own,
            end_ms=int(end_ms),
        )
    policies = {}
    paper = {s: BEHAVIOURS[a] for s, a in zip(STATE_LABELS, PAPER_POLICY, strict=True)}
    for lid, rows in tables.items():
        if not rows:
            continue
        by_state = {r.get("state"): r for r in rows if isinstance(r, dict)}
        greedy = {s: _greedy_or_tie(by_state.get(s, {})) for s in STATE_LABELS}
        if all(greedy.values()):
            policies[lid] = greedy
    duration = meta.get("duration_ms", "")
    planned = int(duration) if duration.isdigit() else None
    return Picture(
        source=path.name,
        scenario=meta.get("scenario", "?"),
        seed=meta.get("seed", "?"),
        mode=mode,
        end_s=end_ms / 1000,
        interrupted=planned is not None and end_ms + 1000 < planned,
        robots=robots,
        policies=policies,
        paper=paper,
        gaps=gaps,
        warning=warning,
        acting=acting,
    )
