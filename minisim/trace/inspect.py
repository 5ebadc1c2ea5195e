"""``minisim inspect TRACE``: what a trace holds, read back with the mcap reader alone."""

from __future__ import annotations

import datetime as dt
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import orjson
from rich.console import Console
from rich.table import Table

from minisim.model.spaces import BEHAVIOURS, SHORT_NAMES
from minisim.textfile import missing
from minisim.trace.reading import Trace, TraceError
from minisim.units import format_duration


class InspectError(Exception):
    """The trace cannot be read."""


def _utc(ns: int) -> dt.datetime:
    return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC).replace(tzinfo=None)


def _greedy_or_tie(row: dict[str, Any]) -> str:
    values = [row[b] for b in BEHAVIOURS if b in row]
    return "tie" if values and values.count(max(values)) > 1 else row["greedy"]


def inspect_trace(path: Path | str) -> dict[str, Any]:
    """A summary of a trace: time range, topics with counts, metadata, behaviours run and how
    they ended, and each learner's final greedy policy (its last Q-table snapshot).

    A damaged chunk is skipped (:mod:`minisim.trace.reading`): the counts are of the messages
    read, ``unread`` holds what each topic lost and ``warning`` says which records were damaged
    ("" when none was)."""
    path = Path(path)
    if path.is_dir():
        raise InspectError(f"{path}: a folder; inspect takes one .mcap trace")
    if not path.exists():
        raise InspectError(f"{path}: {missing(path)}")
    if not path.is_file():
        raise InspectError(f"{path}: not a regular file; inspect takes one .mcap trace")
    try:
        with Trace(path) as trace:
            stats = trace.statistics
            wanted = [
                ch.topic
                for ch in trace.channels.values()
                if ch.topic.endswith("/behaviour") or ch.topic.endswith("/qtable")
            ]
            outcomes: dict[str, Counter] = defaultdict(Counter)
            policies: dict[str, list[tuple[str, str, str]]] = {}
            for channel, message in trace.messages(topics=wanted):
                if channel.topic.endswith("/behaviour"):
                    # Each message carries the behaviour that ended at its instant, if any.
                    m = orjson.loads(message.data)["ended"]
                    if m["outcome"]:
                        robot = channel.topic[: -len("/behaviour")] or "robot"
                        outcomes[f"{robot}:{m['behaviour_name']}"][m["outcome"]] += 1
                else:
                    learner = channel.topic.split("/")[2]
                    rows = orjson.loads(message.data)["rows"]
                    # A state whose maximum is shared is a tie (docs/model.md §9), as in the
                    # summary. The last snapshot read is the final one.
                    policies[learner] = [(r["state"], _greedy_or_tie(r), r["paper"]) for r in rows]
            topics: Counter[str] = Counter()
            unread: Counter[str] = Counter()
            for cid, ch in trace.channels.items():
                count = stats.channel_message_counts.get(cid, 0)
                topics[ch.topic] += trace.read_counts[cid]
                unread[ch.topic] += max(0, count - trace.read_counts[cid])
    except TraceError as exc:
        raise InspectError(str(exc)) from None
    except (OSError, ValueError, KeyError, TypeError, IndexError) as exc:
        raise InspectError(f"{path}: cannot read the trace ({exc})") from None
    if not topics and not trace.metadata:  # every trace minisim writes has its run's metadata
        raise InspectError(f"{path}: an MCAP file with no messages and no run's metadata")
    return {
        "path": str(path),
        "start": _utc(stats.message_start_time),
        "end": _utc(stats.message_end_time),
        "messages": sum(topics.values()),
        "topics": dict(sorted(topics.items())),
        "unread": {t: n for t, n in sorted(unread.items()) if n},
        "warning": trace.warning(),
        "metadata": trace.metadata,
        "attachments": trace.attachments,
        "outcomes": {k: dict(v) for k, v in sorted(outcomes.items())},
        "policies": policies,
    }


def _width(table: Table, console: Console) -> int:
    """The width ``table`` takes unconstrained (rich's own measure is capped at the console's)."""
    return console.measure(table, options=console.options.update_width(10_000)).maximum


def _policy_tables(info: dict[str, Any], console: Console) -> list[Table]:
    """The final greedy policies: one table with a column per learner if it fits the console,
    else one table per learner. State labels are never cut."""
    policies = info["policies"]
    learners = list(policies)
    first = policies[learners[0]]
    title = "Final greedy policy (last Q-table snapshot; ✓: the paper's)"
    longest = max(len(state) for state, _, _ in first)

    def table(columns: list[str], title: str) -> Table:
        t = Table(title=title)
        t.add_column("state", no_wrap=True, min_width=longest)
        t.add_column("paper", no_wrap=True)
        for c in columns:
            t.add_column(c, no_wrap=True)
        return t

    def cell(lid: str, i: int, paper: str) -> str:
        greedy = policies[lid][i][1]
        return "[green]✓[/]" if greedy == paper else f"[red]{SHORT_NAMES.get(greedy, greedy)}[/]"

    wide = table(learners, title)
    for i, (state, _, paper) in enumerate(first):
        wide.add_row(
            state, SHORT_NAMES.get(paper, paper), *(cell(lid, i, paper) for lid in learners)
        )
    if _width(wide, console) <= console.width:
        return [wide]
    tables = []
    for lid in learners:
        t = table([lid], f"{lid}: final greedy policy (✓: the paper's)")
        for i, (state, _, paper) in enumerate(first):
            t.add_row(state, SHORT_NAMES.get(paper, paper), cell(lid, i, paper))
        tables.append(t)
    return tables


def render(info: dict[str, Any], console: Console) -> None:
    """Print :func:`inspect_trace`'s summary as rich tables, readable at 80 columns and in pipes
    (nothing is cut: long behaviour names are abbreviated, with a legend)."""
    meta = info["metadata"].get("minisim", {})
    console.print(
        f"[bold]{info['path']}[/]: {meta.get('scenario', '?')}, seed {meta.get('seed', '?')}, "
        f"{meta.get('mode', '?')} mode, minisim {meta.get('minisim_version', '?')}"
    )
    console.print(
        f"{info['start']:%Y-%m-%d %H:%M:%S} → {info['end']:%Y-%m-%d %H:%M:%S} "
        f"({info['end'] - info['start']}), {info['messages']} messages"
        + (f" read, {sum(info['unread'].values())} unread (damaged)" if info["unread"] else "")
    )
    planned = meta.get("duration_ms", "")
    lived = info["end"] - info["start"]
    if planned.isdigit() and lived < dt.timedelta(milliseconds=int(planned)):
        lived_ms = lived // dt.timedelta(milliseconds=1)
        console.print(
            f"[yellow]stopped early[/]: {format_duration(lived_ms)} of the "
            f"{format_duration(int(planned))} the run was to live (interrupted, or killed and "
            "recovered)"
        )
    console.print(f"attachments: {', '.join(info['attachments']) or 'none'}")
    topics = Table(title="Topics")
    topics.add_column("topic", no_wrap=True)
    topics.add_column("messages", justify="right")
    if info["unread"]:
        topics.add_column("unread", justify="right")
    for topic, n in info["topics"].items():
        lost = [str(info["unread"].get(topic, 0))] if info["unread"] else []
        topics.add_row(topic, str(n), *lost)
    console.print(topics)

    runs = Table(title="Behaviours run")
    for col in ("robot", "behaviour", "success", "failed", "lost"):
        left = col in ("robot", "behaviour")
        runs.add_column(col, justify="left" if left else "right", no_wrap=left)
    for key, counts in info["outcomes"].items():
        robot, behaviour = key.split(":")
        runs.add_row(
            robot.lstrip("/"),
            behaviour,
            *(str(counts.get(k, 0)) for k in ("success", "failed", "lost")),
        )
    console.print(runs)

    if info["policies"]:
        for table in _policy_tables(info, console):
            console.print(table)
        shown = {n for rows in info["policies"].values() for _, g, p in rows for n in (g, p)}
        legend = [f"{short} = {name}" for name, short in SHORT_NAMES.items() if name in shown]
        # Packed into lines by hand: rich would break a line inside a "short = name" pair.
        lines, line = [], "abbreviated:"
        for i, pair in enumerate(legend):
            pair += "," if i < len(legend) - 1 else ""
            if len(line) + 1 + len(pair) > console.width:
                lines.append(line)
                line = " " * len("abbreviated:")
            line += f" {pair}"
        if legend:
            console.print("\n".join([*lines, line]), soft_wrap=True)
        agree = ", ".join(
            f"{lid} {sum(g == p for _, g, p in rows)}/16" for lid, rows in info["policies"].items()
        )
        console.print(f"agreement with the paper: {agree}")
