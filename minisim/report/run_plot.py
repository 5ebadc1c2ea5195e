"""``minisim plot``: one PNG of a whole run, from its summary or its trace, no viewer needed.

The figure a researcher pastes into a lab notebook: wellbeing over the run (one panel per robot,
side by side on the same axes in twins mode), the share of each hour spent in each behaviour,
the temperature the real steps were chosen at, failures per hour, and every learner's greedy
policy beside the paper's Fig. 7. Both sources give the same per-hour series
(:mod:`minisim.measure.hourly`): a summary carries them under ``hourly``; a trace is binned here
from
its public topics (``traces/README.md``), read defensively so that a trace with more or merged
topics still plots.

:func:`load` reads a source into a :class:`Picture` (or raises :class:`PlotError`, a located
message), :func:`figure` draws it and returns the Figure (the tests read its axes), :func:`save`
writes the PNG atomically, marked as minisim's so the output policy recognises it.
"""

from __future__ import annotations

import datetime as dt
import json
import math
from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

import attrs
import numpy as np
import orjson

from minisim import __version__
from minisim.measure import hourly
from minisim.model.spaces import BEHAVIOURS, PAPER_POLICY, SHORT_NAMES, STATE_LABELS
from minisim.report.style import COLOURS
from minisim.runner import outputs

if TYPE_CHECKING:  # matplotlib is imported when drawing: a refused input does not wait for it
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure

#: The trace's wellbeing is read on this grid (its drives are exact between messages).
TRACE_SAMPLE_MS = 60_000
TIE = "tie"

TITLE_WELLBEING = "wellbeing"
TITLE_BEHAVIOURS = "behaviour shares per hour"
TITLE_TEMPERATURE = "temperature of the real steps (mean per hour)"
TITLE_FAILURES = "failures per hour"
TITLE_POLICY = "greedy policy per state vs the paper's Fig. 7"


class PlotError(Exception):
    """A source that cannot be plotted: the message names the file and what is wrong."""


@attrs.frozen
class Picture:
    """What the figure shows, whichever source it came from.

    ``robots``: per robot (``robot`` in shared mode, each learner's in twins mode), its
    per-hour series in the summary's ``hourly`` layout; ``policies``: per learner, state label
    -> greedy behaviour or ``"tie"``; ``acting``: the shared robot's acting learner, if known.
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


# --------------------------------------------------------------------------- reading


def load(path: Path) -> Picture:
    """The picture of a summary JSON or an MCAP trace (told apart by their first bytes)."""
    path = Path(path)
    if path.is_dir():
        raise PlotError(f"{path}: a folder; plot takes a run's summary (.json) or trace (.mcap)")
    if not path.exists():
        raise PlotError(f"{path}: no such file")
    if not path.is_file():
        raise PlotError(f"{path}: not a regular file; plot takes a summary or a trace")
    try:
        with path.open("rb") as f:
            head = f.read(len(outputs.MCAP_MAGIC))
    except OSError as exc:
        raise PlotError(f"{path}: cannot read it: {exc.strerror}") from None
    if head == outputs.MCAP_MAGIC:
        return from_trace(path)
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
    if not (_is_number(end_s) and end_s > 0):
        end_s = first["bin_seconds"] * hours.pop()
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


def _start_ns(meta: Mapping[str, str], fallback: int) -> int:
    try:
        start = dt.datetime.fromisoformat(meta["start"])
    except (KeyError, TypeError, ValueError):
        return fallback
    if start.tzinfo is None:
        start = start.replace(tzinfo=dt.UTC)
    return round(start.timestamp()) * 1_000_000_000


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
    """The picture of an MCAP trace of ``minisim run``, binned from its topics."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise PlotError(
                    f"{path}: no summary section (a killed run's trace? `minisim recover` "
                    "makes a complete one)"
                )
            stats = summary.statistics
            # In the order the run registered them (robots and learners as the run lists them),
            # so the panels come in the same order every time.
            topics = list(
                dict.fromkeys(summary.channels[c].topic for c in sorted(summary.channels))
            )
            meta = next(
                (dict(m.metadata) for m in reader.iter_metadata() if m.name == "minisim"), {}
            )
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
            t0 = _start_ns(meta, stats.message_start_time)
            end_ms = max(1, (stats.message_end_time - t0) // 1_000_000)
            of_topic = {f"{p}/drives": (r, "drives") for r, p in prefixes.items()}
            of_topic.update({f"{p}/behaviour": (r, "behaviour") for r, p in prefixes.items()})
            steps_topics = [t for t in topics if t.endswith("/step") and "learner" in t]
            qtable_topics = [t for t in topics if _learner_of(t, "qtable")]
            wellbeing: dict[str, tuple[list[int], list[float]]] = defaultdict(lambda: ([], []))
            steps: dict[str, _Steps] = defaultdict(_Steps)
            temps: dict[str, tuple[list[int], list[float | None]]] = defaultdict(lambda: ([], []))
            tables: dict[str, list] = {_learner_of(t, "qtable") or "": [] for t in qtable_topics}
            wanted = [*of_topic, *steps_topics, *qtable_topics]
            for _, channel, message in reader.iter_messages(topics=wanted):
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
                elif topic in steps_topics:
                    for lid, temp in _step_temperatures(topic, m):
                        temps[lid][0].append(t_ms)
                        temps[lid][1].append(temp if _is_number(temp) and temp > 0 else None)
    except (McapError, OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise PlotError(
            f"{path}: cannot read the trace ({exc}); if its run was killed, `minisim recover` "
            "salvages the .part it left"
        ) from None
    robots = {}
    for robot in prefixes:
        t, w = wellbeing.get(robot, ([], []))
        if not t:
            raise PlotError(f"{path}: no wellbeing on {prefixes[robot]}/drives")
        grid = np.arange(0, end_ms, TRACE_SAMPLE_MS)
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
    )


# --------------------------------------------------------------------------- drawing


def _time_axis(end_s: float) -> tuple[float, str]:
    """Seconds per x unit and its label: hours for runs of up to two days, else days."""
    return (3600.0, "hours") if end_s <= 2 * 86400 else (86400.0, "days")


def _edges(h: Mapping[str, Any], end_s: float, unit_s: float) -> np.ndarray:
    """The hours' edges in x units, the last one at the run's end (a last hour may be short):
    every series is drawn as steps over its hours, so even a single hour shows."""
    n = len(h["wellbeing"]["mean"])
    return np.minimum(np.arange(n + 1) * h["bin_seconds"], max(end_s, 1e-9)) / unit_s


def _floats(values: Iterable[float | None]) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in values], dtype=float)


def _robot_label(picture: Picture, robot: str) -> str:
    if picture.mode == "twins":
        return f"{robot}'s robot"
    return f"the robot ({picture.acting} acting)" if picture.acting else "the robot"


def _draw_wellbeing(ax: Axes, h: Mapping[str, Any], edges: np.ndarray, colour: str) -> None:
    w = h["wellbeing"]
    ax.stairs(
        _floats(w["max"]),
        edges,
        baseline=_floats(w["min"]),
        fill=True,
        color=colour,
        alpha=0.2,
        lw=0,
        label="min-max in the hour",
    )
    ax.stairs(
        _floats(w["mean"]), edges, baseline=None, color=colour, lw=1.5, label="mean in the hour"
    )
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)


BEHAVIOUR_COLOURS = [
    "#4c72b0",
    "#8c8c8c",
    "#dd8452",
    "#c44e52",
    "#937860",
    "#55a868",
    "#8172b3",
    "#da8bc3",
]


def _draw_shares(ax: Axes, h: Mapping[str, Any], edges: np.ndarray) -> None:
    """The hours' shares stacked in behaviour order, idle time on top."""
    shares = np.array([h["behaviours"][b] for b in BEHAVIOURS], dtype=float)
    idle = np.clip(1 - shares.sum(axis=0), 0, 1)
    bottom = np.zeros(shares.shape[1])
    layers = [*zip(BEHAVIOURS, shares, BEHAVIOUR_COLOURS, strict=True)]
    for label, share, colour in [*layers, ("idle (no behaviour)", idle, "#eeeeee")]:
        top = bottom + share
        ax.stairs(top, edges, baseline=bottom, fill=True, color=colour, lw=0, label=label)
        bottom = top
    ax.set_ylim(0, 1)


def _draw_policy(ax: Axes, picture: Picture) -> None:
    learners = list(picture.policies)
    ax.set_axis_off()
    ax.set_title(TITLE_POLICY, fontsize=10)
    if not learners:
        ax.text(0.5, 0.5, "no Q table in the source", ha="center", va="center")
        return
    cells, colours = [], []
    for state in STATE_LABELS:
        paper = picture.paper[state]
        row, row_colours = [SHORT_NAMES.get(paper, paper)], ["#ffffff"]
        for lid in learners:
            action = picture.policies[lid][state]
            row.append(
                "tie"
                if action == TIE
                else "✓"
                if action == paper
                else SHORT_NAMES.get(action, action)
            )
            row_colours.append(
                "#ffeda0" if action == TIE else "#c7e9c0" if action == paper else "#fcbba1"
            )
        cells.append(row)
        colours.append(row_colours)
    agree = {
        lid: sum(picture.policies[lid][s] == picture.paper[s] for s in STATE_LABELS)
        for lid in learners
    }
    table = ax.table(
        cellText=cells,
        cellColours=colours,
        rowLabels=list(STATE_LABELS),
        colLabels=["Fig. 7", *(f"{lid}\n{agree[lid]}/16" for lid in learners)],
        loc="upper center",
        cellLoc="center",
        bbox=[0.32, 0.12, 0.68, 0.86],
    )
    table.auto_set_font_size(False)
    table.set_fontsize(7.5)
    legend = ", ".join(f"{s} = {b}" for b, s in SHORT_NAMES.items())
    ax.text(
        0.0,
        0.06,
        "✓ (green): the paper's action; red: another; tie (yellow): no single best action.\n"
        + legend,
        fontsize=7,
        va="top",
        wrap=True,
        transform=ax.transAxes,
    )


def figure(picture: Picture) -> Figure:
    """The whole-run figure of ``picture`` (not saved: :func:`save` writes it)."""
    from matplotlib.figure import Figure

    robots = list(picture.robots)
    n = len(robots)
    unit_s, unit = _time_axis(picture.end_s)
    fig = Figure(figsize=(4.6 * n + 6.4, 12.5), layout="constrained")
    grid = fig.add_gridspec(4, n + 1, width_ratios=[*([1.0] * n), 1.25 if n > 1 else 1.0])
    first_w = first_x = None
    wellbeing_axes: list[Axes] = []
    for i, robot in enumerate(robots):
        h = picture.robots[robot]
        x = _edges(h, picture.end_s, unit_s)
        colour = COLOURS.get(robot, "black") if picture.mode == "twins" else "black"
        ax = fig.add_subplot(grid[0, i], sharey=first_w, sharex=first_x)
        first_w = first_w or ax
        first_x = first_x or ax
        _draw_wellbeing(ax, h, x, colour)
        ax.set_title(f"{TITLE_WELLBEING}: {_robot_label(picture, robot)}", fontsize=10)
        if i == 0:
            ax.set_ylabel("wellbeing (Eq. 10)")
            ax.legend(fontsize=7, loc="lower right")
        else:
            ax.tick_params(labelleft=False)
        wellbeing_axes.append(ax)
        bx = fig.add_subplot(grid[1, i], sharex=first_x)
        _draw_shares(bx, h, x)
        bx.set_title(f"{TITLE_BEHAVIOURS}: {_robot_label(picture, robot)}", fontsize=10)
        if i == 0:
            bx.set_ylabel("share of the hour")
        else:
            bx.tick_params(labelleft=False)
        if i == n - 1:
            bx.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    tx = fig.add_subplot(grid[2, :n], sharex=first_x)
    drawn = 0
    for robot in robots:
        h = picture.robots[robot]
        x = _edges(h, picture.end_s, unit_s)
        # Learners with the same schedule see the same visits in shared mode, so their
        # temperatures are the same: one line, all of their names on it.
        same: dict[bytes, list[str]] = {}
        series = {}
        for lid, values in h["temperature"].items():
            y = _floats(values)
            if np.any(y > 0):
                same.setdefault(y.tobytes(), []).append(lid)
                series[lid] = y
        for lids in same.values():
            lids.sort(key=lambda lid: lid != picture.acting)  # the acting learner first
            lid, y = lids[0], series[lids[0]]
            acting = picture.mode == "shared" and lid == picture.acting
            label = " = ".join([f"{lid} (acting)" if acting else lid, *lids[1:]])
            tx.stairs(
                y,
                x,
                baseline=None,
                color=COLOURS.get(lid),
                lw=2.2 if acting else 1.2,
                label=label,
                ls="-" if acting or picture.mode == "twins" or not picture.acting else "--",
            )
            drawn += 1
    tx.set_title(TITLE_TEMPERATURE, fontsize=10)
    tx.set_ylabel("Boltzmann T")
    if drawn:
        tx.set_yscale("log")
        tx.legend(fontsize=7, loc="upper right")
    else:
        tx.text(
            0.5,
            0.5,
            "no temperature (no Boltzmann learner, or no steps)",
            ha="center",
            va="center",
            transform=tx.transAxes,
        )
    tx.grid(alpha=0.3)
    fx = fig.add_subplot(grid[3, :n], sharex=first_x)
    for robot in robots:
        h = picture.robots[robot]
        colour = COLOURS.get(robot, "black") if picture.mode == "twins" else "#c44e52"
        fx.stairs(
            h["failures"],
            _edges(h, picture.end_s, unit_s),
            baseline=None,
            color=colour,
            label=_robot_label(picture, robot),
        )
    fx.set_title(TITLE_FAILURES, fontsize=10)
    fx.set_ylabel("failed or lost (D-6)")
    fx.set_xlabel(f"{unit} since the start")
    fx.set_ylim(bottom=0)
    fx.set_xlim(0, picture.end_s / unit_s)
    fx.grid(alpha=0.3)
    if n > 1:
        fx.legend(fontsize=7, loc="upper right")
    _draw_policy(fig.add_subplot(grid[:, n]), picture)
    end = f"{picture.end_s / unit_s:g} {unit}"
    fig.suptitle(
        f"{picture.scenario}, seed {picture.seed}, {picture.mode} mode, {end}"
        + (" (interrupted)" if picture.interrupted else "")
        + f"  —  from {picture.source}",
        fontsize=11,
    )
    return fig


def save(fig: Figure, path: Path) -> Path:
    """Write ``fig`` as a PNG at ``path`` atomically, tagged ``Software: minisim`` (how the
    output policy recognises a plot it may replace)."""
    outputs.write_figure(fig, path, dpi=100, metadata={"Software": f"minisim {__version__}"})
    return path
