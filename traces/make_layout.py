#!/usr/bin/env python3
"""Write traces/foxglove-layout.json: one layout, two tabs (Overview, Detail).

    python traces/make_layout.py [OUT.json]   (default: traces/foxglove-layout.json beside it)

The layout is generated so that panel geometry, colours and the user script stay consistent;
the JSON is what is shipped (and what tests/test_trace_layout.py checks).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from minisim.model.spaces import BEHAVIOURS

# Tableau 10
C = [
    "#4e79a7",
    "#f28e2b",
    "#e15759",
    "#76b7b2",
    "#59a14f",
    "#edc948",
    "#b07aa1",
    "#ff9da7",
    "#9c755f",
    "#bab0ac",
]
LEARNER = "dyna_q_plus"
Q_TOPIC = f"/learner/{LEARNER}/qtable"
Q_OUT = f"/studio_script/{LEARNER}_qtable"

LAYOUT = Path(__file__).resolve().parent / "foxglove-layout.json"
TAB_OVERVIEW = "Overview"
TAB_DETAIL = "Detail"


def path(value, label, color, **kw):
    return {
        "value": value,
        "enabled": True,
        "timestampMethod": "receiveTime",
        "label": label,
        "color": color,
        **kw,
    }


def plot(
    title,
    paths,
    legend_width,
    *,
    ymin=None,
    ymax=None,
    values=True,
    xlabel=None,
    legend="left",
    xticks=True,
):
    cfg = {
        "foxglovePanelTitle": title,
        "lichtblickPanelTitle": title,
        "paths": paths,
        "showXAxisLabels": xticks,
        "showYAxisLabels": True,
        "showLegend": True,
        # "left": one row per series beside the plot, `sidebarDimension` px wide. ("top" makes
        # the legend `sidebarDimension` px *high*, which hid a series at 1920x1080.)
        "legendDisplay": legend,
        "sidebarDimension": legend_width,
        "showPlotValuesInLegend": values,
        "isSynced": True,
        "xAxisVal": "timestamp",
    }
    if ymin is not None:
        cfg["minYValue"] = ymin
    if ymax is not None:
        cfg["maxYValue"] = ymax
    if xlabel:
        cfg["xAxisLabel"] = xlabel
    return cfg


def states(title, paths, follow_s=None):
    cfg = {
        "foxglovePanelTitle": title,
        "lichtblickPanelTitle": title,
        "paths": [
            {"value": v, "label": lab, "enabled": True, "timestampMethod": "receiveTime"}
            for v, lab in paths
        ],
        "isSynced": True,
        "showPoints": False,
    }
    if follow_s:
        cfg["xAxisRange"] = follow_s  # the last follow_s seconds up to the current time
        cfg["xAxisLabel"] = "seconds since the start of the run"
    return cfg


def window_plot(title, series, fields, *, ymax=None, xlabel=None):
    """A Plot of the latest /last_hour message's arrays: x its points' clock hours. It reads
    one message whatever the length of the run (a timestamp Plot loads every message)."""
    cfg = plot(
        title,
        [
            path(f"/last_hour.{series}[:].{name}", name, color, lineSize=2 if i == 4 else 1)
            for i, (name, color) in enumerate(fields)
        ],
        150,
        ymin=0,
        ymax=ymax,
        values=False,
        xlabel=xlabel,
    )
    cfg["xAxisVal"] = "currentCustom"
    cfg["xAxisPath"] = {"value": f"/last_hour.{series}[:].clock_h", "enabled": True}
    cfg["isSynced"] = False  # its x axis is clock hours, not the run's time
    return cfg


def table(title, topic_path):
    # The Table panel's toolbar shows its message path, not the title (Lichtblick 1.28, Foxglove)
    return {"foxglovePanelTitle": title, "lichtblickPanelTitle": title, "topicPath": topic_path}


def split(direction, pct, first, second):
    return {"direction": direction, "splitPercentage": pct, "first": first, "second": second}


def col(*items):
    """items: (node, weight) ... -> nested column splits with the given relative heights."""
    (node, w), rest = items[0], items[1:]
    if not rest:
        return node
    total = w + sum(x[1] for x in rest)
    return split("column", round(100 * w / total, 1), node, col(*rest))


XLABEL = (
    "seconds since the start of the run: 3,600 s is an hour, 86,400 s a day"
    " (the timeline below shows the date)"
)
#: The Detail tab's span: /last_hour's (minisim.trace.last_hour.SPAN_MS).
WINDOW_S = 3600
WINDOW_XLABEL = (
    "clock hours (14.5 is 14:30; past 24 after midnight) of the hour up to the latest ten-minute"
    " mark at or before the current time"
)

Q_SCRIPT = f'''// Splits the {LEARNER} Q table (16 states) into two tables of 8 rows,
// because the Table panel shows 10 rows per page. To look at another learner,
// change "{LEARNER}" in `inputs` (q_learning, q_lambda); the output topic keeps its name.
import {{ Input }} from "./types";

export const inputs = ["{Q_TOPIC}"];
export const output = "{Q_OUT}";

type Row = {{
  state: string;
  greedy: string;
  paper: string;
{chr(10).join(f"  {b}: number;" for b in BEHAVIOURS)}
}};

type Output = {{
  rest_and_play: Row[];
  socialise_and_learn: Row[];
}};

export default function script(event: Input<"{Q_TOPIC}">): Output {{
  const rows = event.message.rows as Row[];
  return {{ rest_and_play: rows.slice(0, 8), socialise_and_learn: rows.slice(8, 16) }};
}}
'''


def build() -> dict:
    h = "/overview/hour"
    cfg: dict[str, dict] = {}

    # ---------------------------------------------------------------- Overview tab
    cfg["Plot!ov_wellbeing"] = plot(
        "Wellbeing per hour: mean, min, max",
        [
            path(f"{h}.wellbeing.mean", "mean", C[4], lineSize=1.5),
            path(f"{h}.wellbeing.min", "min", "#8cd17d", lineSize=1),
            path(f"{h}.wellbeing.max", "max", "#8cd17d", lineSize=1),
        ],
        120,
        ymin=0,
        ymax=100,
        values=False,
    )
    cfg["Plot!ov_behaviours"] = plot(
        "Behaviours per hour (share of the time)",
        [path(f"{h}.share.{b}", b, C[i]) for i, b in enumerate(BEHAVIOURS)]
        + [path(f"{h}.share.idle", "idle", C[9])],
        190,
        ymin=0,
        ymax=1,
        values=False,
    )
    cfg["Plot!ov_temperature"] = plot(
        "Temperature (hourly mean)",
        [path("/learners/hour.temperature", "temperature", C[2])],
        140,
        ymin=0,
        values=False,
        legend="none",
        xticks=False,
    )
    cfg["Plot!ov_reward"] = plot(
        "Reward (hourly mean, Eq. 9)",
        [path("/learners/hour.reward", "reward", C[0])],
        110,
        values=False,
        legend="none",
        xticks=False,
    )
    cfg["Plot!ov_failures"] = plot(
        "Failures, losses, perception errors per hour",
        [
            path(f"{h}.failures", "failures", C[2]),
            path(f"{h}.losses", "losses", C[1]),
            path(f"{h}.perception.misses", "missed", C[6]),
            path(f"{h}.perception.false_detections", "invented", C[8]),
        ],
        130,
        ymin=0,
        values=False,
    )
    cfg["Table!ov_q_rest_play"] = table(
        "Dyna-Q+ Q table: rest and play states", f"{Q_OUT}.rest_and_play"
    )
    cfg["Table!ov_q_socialise_learn"] = table(
        "Dyna-Q+ Q table: socialise and learn states", f"{Q_OUT}.socialise_and_learn"
    )
    cfg["Plot!ov_household"] = plot(
        "With the robot per hour",
        [
            path(f"{h}.with_robot.someone", "someone (share)", C[0]),
            path(f"{h}.with_robot.count", "people (mean)", C[6]),
        ],
        170,
        ymin=0,
        values=False,
        xlabel=XLABEL,
    )
    cfg["StateTransitions!ov_presence"] = states(
        "Who is with the robot",
        [
            ("/household/presence.people_with_robot", "people with the robot"),
            ("/household/presence.someone_with_robot", "someone with the robot"),
        ],
    )
    # The Q tables need ~1070 px for their 12 columns and ~330 px for 8 rows + pager.
    overview = split(
        "row",
        43,
        col(
            ("Plot!ov_wellbeing", 20),
            ("Plot!ov_behaviours", 33),
            (split("row", 50, "Plot!ov_temperature", "Plot!ov_reward"), 14),
            ("Plot!ov_failures", 18),
            ("Plot!ov_household", 15),
        ),
        col(
            ("Table!ov_q_rest_play", 36),
            ("Table!ov_q_socialise_learn", 36),
            ("StateTransitions!ov_presence", 28),
        ),
    )

    # ---------------------------------------------------------------- Detail tab
    # The hour before the current time: plots of the arrays of the latest /last_hour message
    # (x: its points' clock hours), bands that follow the current time over the same hour.
    cfg["Plot!drives"] = window_plot(
        "Drives and wellbeing, the last hour",
        "drives",
        [(d, C[i]) for i, d in enumerate(("tiredness", "boredom", "social", "knowledge"))]
        + [("wellbeing", C[4])],
        ymax=100,
    )
    cfg["Plot!motivations"] = window_plot(
        "Motivations (drive + stimulus effect), the last hour",
        "motivations",
        [(m, C[i]) for i, m in enumerate(("rest", "play", "socialise", "learn"))],
    )
    cfg["Plot!stimuli"] = window_plot(
        "Stimuli, the last hour",
        "stimuli",
        [("user", C[6]), ("music", C[5])],
        ymax=100,
        xlabel=WINDOW_XLABEL,
    )
    cfg["StateTransitions!behaviour"] = states(
        "Behaviour, dominant motivation, household, perception: the hour before now",
        [
            ("/behaviour.behaviour_name", "behaviour"),
            ("/motivations.dominant_name", "dominant motivation"),
            ("/household/presence.someone_with_robot", "someone with the robot"),
            ("/perception.user", "user perceived"),
        ],
        follow_s=WINDOW_S,
    )
    cfg["Table!log"] = table("Log: the last 10 lines", "/log/recent.lines")
    detail = split(
        "row",
        50,
        col(("Plot!drives", 36), ("Plot!motivations", 33), ("Plot!stimuli", 31)),
        col(("StateTransitions!behaviour", 45), ("Table!log", 55)),
    )

    cfg["Tab!main"] = {
        "activeTabIdx": 0,
        "tabs": [
            {"title": TAB_OVERVIEW, "layout": overview},
            {"title": TAB_DETAIL, "layout": detail},
        ],
    }
    return {
        "configById": cfg,
        "globalVariables": {},
        "userNodes": {"qtable-halves": {"name": "Q table in two halves", "sourceCode": Q_SCRIPT}},
        "playbackConfig": {"speed": 1.0},
        "layout": "Tab!main",
    }


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT
    out.write_text(json.dumps(build(), indent=2) + "\n", encoding="utf-8")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
