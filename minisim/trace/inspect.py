"""``minisim inspect TRACE``: what a trace holds, read back with the mcap reader alone."""

from __future__ import annotations

import datetime as dt
from collections import Counter, defaultdict
from pathlib import Path
from typing import Any

import orjson
from mcap.exceptions import McapError
from mcap.reader import make_reader
from rich.console import Console
from rich.table import Table


class InspectError(Exception):
    """The trace cannot be read."""


def _utc(ns: int) -> dt.datetime:
    return dt.datetime.fromtimestamp(ns / 1e9, dt.UTC).replace(tzinfo=None)


def inspect_trace(path: Path | str) -> dict[str, Any]:
    """A summary of a trace: time range, topics with counts, metadata, behaviours run and how
    they ended, and each learner's final greedy policy (its last Q-table snapshot)."""
    path = Path(path)
    if not path.is_file():
        raise InspectError(f"{path}: no such file")
    try:
        with path.open("rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                raise InspectError(
                    f"{path}: no summary section (a killed run? try `minisim recover`)"
                )
            stats = summary.statistics
            topics = {
                ch.topic: stats.channel_message_counts.get(cid, 0)
                for cid, ch in summary.channels.items()
            }
            metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
            attachments = [a.name for a in reader.iter_attachments()]
            behaviour_topics = [t for t in topics if t.endswith("/behaviour")]
            qtable_topics = [t for t in topics if t.endswith("/qtable")]
            outcomes: dict[str, Counter] = defaultdict(Counter)
            for _, channel, message in reader.iter_messages(topics=behaviour_topics):
                m = orjson.loads(message.data)
                if m["event"] == "end":
                    robot = channel.topic[: -len("/behaviour")] or "robot"
                    outcomes[f"{robot}:{m['behaviour_name']}"][m["outcome"]] += 1
            policies: dict[str, list[tuple[str, str, str]]] = {}
            for _, channel, message in reader.iter_messages(topics=qtable_topics):
                learner = channel.topic.split("/")[2]
                rows = orjson.loads(message.data)["rows"]
                policies[learner] = [(r["state"], r["greedy"], r["paper"]) for r in rows]
    except (McapError, OSError, ValueError, KeyError) as exc:
        raise InspectError(f"{path}: cannot read the trace ({exc})") from None
    return {
        "path": str(path),
        "start": _utc(stats.message_start_time),
        "end": _utc(stats.message_end_time),
        "messages": stats.message_count,
        "topics": dict(sorted(topics.items())),
        "metadata": metadata,
        "attachments": attachments,
        "outcomes": {k: dict(v) for k, v in sorted(outcomes.items())},
        "policies": policies,
    }


def render(info: dict[str, Any], console: Console) -> None:
    """Print :func:`inspect_trace`'s summary as rich tables."""
    meta = info["metadata"].get("minisim", {})
    console.print(
        f"[bold]{info['path']}[/]: {meta.get('scenario', '?')}, seed {meta.get('seed', '?')}, "
        f"{meta.get('mode', '?')} mode, minisim {meta.get('minisim_version', '?')}"
    )
    console.print(
        f"{info['start']:%Y-%m-%d %H:%M:%S} → {info['end']:%Y-%m-%d %H:%M:%S} "
        f"({info['end'] - info['start']}), {info['messages']} messages; "
        f"attachments: {', '.join(info['attachments']) or 'none'}"
    )
    topics = Table(title="Topics")
    topics.add_column("topic")
    topics.add_column("messages", justify="right")
    for topic, n in info["topics"].items():
        topics.add_row(topic, str(n))
    console.print(topics)

    runs = Table(title="Behaviours run")
    for col in ("robot", "behaviour", "success", "failed", "lost"):
        runs.add_column(col, justify="left" if col in ("robot", "behaviour") else "right")
    for key, counts in info["outcomes"].items():
        robot, behaviour = key.split(":")
        runs.add_row(
            robot.lstrip("/"),
            behaviour,
            *(str(counts.get(k, 0)) for k in ("success", "failed", "lost")),
        )
    console.print(runs)

    if info["policies"]:
        policy = Table(title="Final greedy policy (last Q-table snapshot; ✓: the paper's)")
        policy.add_column("state")
        policy.add_column("paper")
        learners = list(info["policies"])
        for lid in learners:
            policy.add_column(lid)
        first = info["policies"][learners[0]]
        for i, (state, _, paper) in enumerate(first):
            cells = []
            for lid in learners:
                greedy = info["policies"][lid][i][1]
                cells.append("[green]✓[/]" if greedy == paper else f"[red]{greedy}[/]")
            policy.add_row(state, paper, *cells)
        console.print(policy)
        agree = ", ".join(
            f"{lid} {sum(g == p for _, g, p in rows)}/16" for lid, rows in info["policies"].items()
        )
        console.print(f"agreement with the paper: {agree}")
