"""A hand-written policy in Mini's place against the paper's three learners, same households.

The rule (``minisim.model.policies.hand_rule``): "do what reduces the dominant deficit fastest". For
the dominant motivation of the perceived state, take the behaviour whose net rate (drift plus
effects, as the scenario's model reads them: D-4, D-16) moves that drive toward its ideal
fastest, ties broken by how fast it reduces all four deficits. It may only pick behaviours whose
needs are perceived (D-6), except that it can switch the music on itself: if the best behaviour
needs music that is off, it turns the music on first. It never learns; here it runs through the
Gymnasium environment (``kind = "fixed"`` with ``policy = "hand_rule"`` runs it inside minisim).

The learners run as ``minisim run --mode twins`` runs them (D-13): each in its own copy of the
household, which for the same seed is the household the rule meets in the environment (same
people, same perception noise). Per policy: the mean wellbeing (Eq. 10) over the run and over its
last ``[metrics] window``, the share of behaviours that failed, and how many of the 16 states its
(greedy) policy shares with the paper's Fig. 7 (docs/model.md §9); mean ± sd over the seeds.

    python examples/hand_rule_vs_learners.py [--scenario PATH] [--duration 5d] [--seeds 3]
"""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

import gymnasium
import numpy as np
from rich.console import Console
from rich.table import Table

import minisim.faces.gym  # noqa: F401  (registers minisim/Household-v0)
from minisim.measure.metrics import policy_agreement, tied_states, window_means
from minisim.model.policies import hand_rule
from minisim.model.spaces import (
    BEHAVIOURS,
    LEARNER_IDS,
    N_STATES,
    PAPER_POLICY,
    STATE_LABELS,
)
from minisim.scenario import load_scenario
from minisim.sim import simulation
from minisim.sim.results import Trajectory

ROOT = Path(__file__).resolve().parent.parent
TURN_ON_MUSIC = BEHAVIOURS.index("turn_on_music")


def figures(trajectory: Trajectory, end_ms: int, window_ms: int) -> dict[str, float]:
    samples = trajectory.sample_wellbeing
    _, last = window_means(trajectory.sample_t_ms, samples, end_ms, window_ms)
    failed = sum(o != "success" for o in trajectory.outcome)
    return {
        "wellbeing": statistics.fmean(samples),
        "last": last if last is not None else float("nan"),
        "failures": 100 * failed / max(1, len(trajectory)),
    }


def run_policy(env: gymnasium.Env, seed: int, choose) -> Trajectory:
    """One episode of ``choose(state)`` through the environment; its trajectory."""
    state, _ = env.reset(seed=seed)
    truncated = False
    while not truncated:
        state, _, _, truncated, _ = env.step(choose(state))
    return env.unwrapped.trajectory


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--duration", help='simulated time, e.g. "6h" (default: the scenario\'s)')
    parser.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (default 3)")
    args = parser.parse_args()
    overrides = {"duration": args.duration} if args.duration else {}
    scenario = load_scenario(args.scenario, overrides)
    end, window = scenario.duration_ms, scenario.metrics.window_ms
    rule = hand_rule(scenario.model)

    env = gymnasium.make("minisim/Household-v0", scenario=args.scenario, overrides=overrides)
    rng = np.random.default_rng(0)
    rows: dict[str, list[dict[str, float | None]]] = {}
    for seed in range(args.seeds):
        lived = run_policy(env, seed, rule.__getitem__)
        rows.setdefault("hand rule", []).append(
            {**figures(lived, end, window), "agreement": policy_agreement(rule, PAPER_POLICY)}
        )
        lived = run_policy(env, seed, lambda s: int(rng.integers(len(BEHAVIOURS))))
        rows.setdefault("random", []).append({**figures(lived, end, window), "agreement": None})
        result = simulation.run(scenario, seed, mode="twins", keep_steps=True)
        for lid in (lid for lid in LEARNER_IDS if lid in result.robots):
            robot = result.robots[lid]
            learner = robot.learners[lid]
            agreement = policy_agreement(learner.policy, PAPER_POLICY, tied=tied_states(learner.q))
            rows.setdefault(lid, []).append(
                {**figures(robot.trajectory, end, window), "agreement": agreement}
            )
    env.close()

    hours = window / 3_600_000
    table = Table(
        title=f"{scenario.name}, {end / 3_600_000:g} h, seeds 0..{args.seeds - 1} (mean ± sd)"
    )
    for column in (
        "policy",
        "wellbeing",
        f"wellbeing last {hours:g} h",
        "failed %",
        "agrees with Fig. 7",
    ):
        table.add_column(column, justify="left" if column == "policy" else "right")
    for name, runs in rows.items():

        def cell(key: str, runs=runs) -> str:
            values = [r[key] for r in runs]
            sd = statistics.stdev(values) if len(values) > 1 else 0.0
            return f"{statistics.fmean(values):.1f} ± {sd:.1f}"

        agreement = [r["agreement"] for r in runs if r["agreement"] is not None]
        agrees = f"{statistics.fmean(agreement):.3g}/16" if agreement else "–"
        table.add_row(name, cell("wellbeing"), cell("last"), cell("failures"), agrees)
    console = Console(width=120)
    console.print(table)
    differ = [STATE_LABELS[s] for s in range(N_STATES) if rule[s] != PAPER_POLICY[s]]
    console.print(
        "hand rule = the paper's policy in every state"
        if not differ
        else f"hand rule differs from Fig. 7 in: {', '.join(differ)}"
    )


if __name__ == "__main__":
    main()
