#!/usr/bin/env python3
"""Write traces/foxglove-layout-twins.json: the three learners side by side, for a trace of
``minisim run --mode twins`` (each learner in its own copy of the same household, D-13).

    python traces/make_layout_twins.py [OUT.json]   (default: beside this script)

Two tabs, sized as the shipped layout's are (traces/README.md): *Compare*, the hourly overview
of each twin and their greedy policies side by side; *Detail*, each twin's hour at the current
time (``/<id>/last_hour``) and their behaviours in the hour before it. A test checks that the
JSON is this script's output and that every path resolves in a real twins trace.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from make_layout import WINDOW_S, XLABEL, C, col, path, plot, split, states, table  # noqa: E402

LEARNERS = ("q_learning", "q_lambda", "dyna_q_plus")
NAMES = {"q_learning": "Q-learning", "q_lambda": "Q(λ)", "dyna_q_plus": "Dyna-Q+"}
COLOURS = {"q_learning": C[0], "q_lambda": C[1], "dyna_q_plus": C[2]}
LAYOUT = Path(__file__).resolve().parent / "foxglove-layout-twins.json"
POLICY_OUT = "/studio_script/greedy_policies"
WINDOW_XLABEL = "clock hours of the hour up to the latest ten-minute mark at or before now"

POLICY_SCRIPT = f"""// The three learners' greedy policies side by side, with the paper's (Fig. 7):
// one row per state, from each learner's latest Q table, in two halves of 8 rows
// (a Table shows 10 rows per page). Shown once every learner's table has arrived.
import {{ Input }} from "./types";

export const inputs = [{", ".join(f'"/learner/{lid}/qtable"' for lid in LEARNERS)}];
export const output = "{POLICY_OUT}";

type Row = {{
  state: string;
  paper: string;
{chr(10).join(f"  {lid}: string;" for lid in LEARNERS)}
}};

type Output = {{
  rest_and_play: Row[];
  socialise_and_learn: Row[];
}};

const latest: Record<string, {{ state: string; greedy: string; paper: string }}[]> = {{}};

export default function script(
  event: {" | ".join(f'Input<"/learner/{lid}/qtable">' for lid in LEARNERS)},
): Output | undefined {{
  const learner = event.topic.split("/")[2];
  latest[learner] = event.message.rows as {{ state: string; greedy: string; paper: string }}[];
  if ({" || ".join(f'!latest["{lid}"]' for lid in LEARNERS)}) {{
    return undefined;
  }}
  const rows: Row[] = latest["{LEARNERS[0]}"].map((r, i) => ({{
    state: r.state,
    paper: r.paper,
{chr(10).join(f'    {lid}: latest["{lid}"][i].greedy,' for lid in LEARNERS)}
  }}));
  return {{ rest_and_play: rows.slice(0, 8), socialise_and_learn: rows.slice(8, 16) }};
}}
"""


def each(title: str, field: str, topic: str, **kw) -> dict:
    """A Plot of one hourly field, a series per learner."""
    return plot(
        title,
        [path(f"/{lid}{topic}.{field}", NAMES[lid], COLOURS[lid]) for lid in LEARNERS],
        130,
        values=False,
        **kw,
    )


def hour_of(lid: str) -> dict:
    """A twin's drives and wellbeing in its latest /<id>/last_hour message."""
    drives = ("tiredness", "boredom", "social", "knowledge")
    cfg = plot(
        f"{NAMES[lid]}: drives and wellbeing, the last hour",
        [path(f"/{lid}/last_hour.drives[:].{d}", d, C[i], lineSize=1) for i, d in enumerate(drives)]
        + [path(f"/{lid}/last_hour.drives[:].wellbeing", "wellbeing", C[4], lineSize=2)],
        130,
        ymin=0,
        ymax=100,
        values=False,
        xlabel=WINDOW_XLABEL if lid == LEARNERS[-1] else None,
    )
    cfg["xAxisVal"] = "currentCustom"
    cfg["xAxisPath"] = {"value": f"/{lid}/last_hour.drives[:].clock_h", "enabled": True}
    cfg["isSynced"] = False
    return cfg


def build() -> dict:
    cfg: dict[str, dict] = {}
    cfg["Plot!tw_wellbeing"] = each(
        "Wellbeing per hour (mean), each learner",
        "wellbeing.mean",
        "/overview/hour",
        ymin=0,
        ymax=100,
    )
    cfg["Plot!tw_reward"] = each(
        "Reward per hour (mean, Eq. 9), each learner", "reward", "/learners/hour"
    )
    cfg["Plot!tw_temperature"] = each(
        "Temperature (hourly mean), each learner", "temperature", "/learners/hour", ymin=0
    )
    cfg["Plot!tw_failures"] = each(
        "Failures per hour, each learner", "failures", "/overview/hour", ymin=0, xlabel=XLABEL
    )
    cfg["Table!tw_policy_rest_play"] = table(
        "Greedy policies: rest and play states", f"{POLICY_OUT}.rest_and_play"
    )
    cfg["Table!tw_policy_socialise_learn"] = table(
        "Greedy policies: socialise and learn states", f"{POLICY_OUT}.socialise_and_learn"
    )
    cfg["StateTransitions!tw_presence"] = states(
        "Who is with the robot (the same household for all three)",
        [("/household/presence.people_with_robot", "people with the robot")],
    )
    compare = split(
        "row",
        50,
        col(
            ("Plot!tw_wellbeing", 28),
            ("Plot!tw_reward", 24),
            ("Plot!tw_temperature", 22),
            ("Plot!tw_failures", 26),
        ),
        col(
            ("Table!tw_policy_rest_play", 38),
            ("Table!tw_policy_socialise_learn", 38),
            ("StateTransitions!tw_presence", 24),
        ),
    )
    for lid in LEARNERS:
        cfg[f"Plot!tw_hour_{lid}"] = hour_of(lid)
    cfg["StateTransitions!tw_behaviour"] = states(
        "Each twin's behaviour, and the household: the hour before now",
        [(f"/{lid}/behaviour.behaviour_name", NAMES[lid]) for lid in LEARNERS]
        + [("/household/presence.someone_with_robot", "someone with the robot")],
        follow_s=WINDOW_S,
    )
    detail = split(
        "row",
        55,
        col(*[(f"Plot!tw_hour_{lid}", 1) for lid in LEARNERS]),
        "StateTransitions!tw_behaviour",
    )
    cfg["Tab!main"] = {
        "activeTabIdx": 0,
        "tabs": [
            {"title": "Compare", "layout": compare},
            {"title": "Detail", "layout": detail},
        ],
    }
    return {
        "configById": cfg,
        "globalVariables": {},
        "userNodes": {
            "greedy-policies": {"name": "Greedy policies side by side", "sourceCode": POLICY_SCRIPT}
        },
        "playbackConfig": {"speed": 1.0},
        "layout": "Tab!main",
    }


def main() -> None:
    out = Path(sys.argv[1]) if len(sys.argv) > 1 else LAYOUT
    out.write_text(json.dumps(build(), indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
