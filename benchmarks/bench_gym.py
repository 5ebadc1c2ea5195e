"""Benchmark: the Gymnasium environment over the 5-day lockdown scenario, against the bare run.

Three timings, interleaved, medians of several runs, all in this process (elaboration included):

* ``bare run``: ``simulation.run`` with Q-learning the only learner (it acts and learns), the
  cheapest built-in learner, no trace.
* ``Q-learning via env``: the same learner, same seed, driven through ``gymnasium.make``'s env
  (its own select/update around ``step()``). It lives the identical trajectory (checked), so the
  difference from the bare run is the environment's overhead, per step.
* ``random via env``: a random agent (actions drawn in advance from a seeded numpy generator, so
  the agent's own cost is not measured) through ``gymnasium.make``'s env and through the
  unwrapped ``HouseholdEnv`` (without Gymnasium's OrderEnforcing and PassiveEnvChecker).

    python benchmarks/bench_gym.py [--repeats 5] [--scenario PATH]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import gymnasium
import numpy as np

import minisim.faces.gym  # noqa: F401  (registers minisim/Household-v0)
from minisim.faces.gym import ENV_ID
from minisim.scenario import load_scenario
from minisim.sim import simulation

ROOT = Path(__file__).resolve().parent.parent
ONLY_Q = {"learning.learners": ["q_learning"], "learning.acting": "q_learning"}


def bare(scenario, seed: int) -> tuple[float, int, np.ndarray]:
    t0 = time.perf_counter()
    result = simulation.run(scenario, seed)
    wall = time.perf_counter() - t0
    robot = result.robots["robot"]
    return wall, robot.tally.actions, robot.learners["q_learning"].q


def q_learning_via_env(env, scenario, seed: int) -> tuple[float, int, np.ndarray]:
    cfg = dict(scenario.learning.learners)["q_learning"]
    learner = simulation.make_learner(cfg, simulation.learner_rng(seed, "q_learning"))
    t0 = time.perf_counter()
    s, _ = env.reset(seed=seed)
    steps = 0
    while True:
        a = learner.select(s)
        s2, r, _, truncated, _ = env.step(a)
        if truncated:
            break
        learner.update(s, a, r, s2)
        steps += 1
        s = s2
    return time.perf_counter() - t0, steps, learner.q


def random_via_env(env, seed: int) -> tuple[float, int]:
    actions = np.random.default_rng(seed).integers(0, 8, size=1_000_000).tolist()
    t0 = time.perf_counter()
    env.reset(seed=seed)
    steps = 0
    truncated = False
    while not truncated:
        _, _, _, truncated, _ = env.step(actions[steps])
        steps += 1
    return time.perf_counter() - t0, steps


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "scenarios/lockdown-house.toml")
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    scenario = load_scenario(args.scenario, ONLY_Q)
    env = gymnasium.make(ENV_ID, scenario=args.scenario, overrides=ONLY_Q)
    raw = env.unwrapped

    times: dict[str, list[float]] = {"bare": [], "q_env": [], "random": [], "random_raw": []}
    steps: dict[str, int] = {}
    for i in range(args.repeats):
        t, n, q_bare = bare(scenario, i)
        times["bare"].append(t)
        steps["bare"] = n
        t, n, q_env = q_learning_via_env(env, scenario, i)
        assert n == steps["bare"] and np.array_equal(q_env, q_bare), "not the same run"
        times["q_env"].append(t)
        t, steps["random"] = random_via_env(env, i)
        times["random"].append(t)
        times["random_raw"].append(random_via_env(raw, i)[0])
    env.close()

    med = {k: statistics.median(v) for k, v in times.items()}
    days = scenario.duration_ms / 86_400_000
    print(f"scenario {scenario.name}: {days:g} simulated days, median of {args.repeats} runs")
    n = steps["bare"]
    print(f"bare run (Q-learning acts)  : {med['bare']:.3f} s, {n} steps")
    print(f"Q-learning via env          : {med['q_env']:.3f} s, the same {n} steps")
    overhead = (med["q_env"] - med["bare"]) / n
    print(
        f"  ratio env/bare {med['q_env'] / med['bare']:.2f}x, "
        f"environment overhead {1e6 * overhead:.1f} µs per step"
    )
    r = steps["random"]
    print(
        f"random agent via env        : {med['random']:.3f} s, {r} steps in the last run, "
        f"{1e6 * med['random'] / r:.1f} µs per step (target < 1.5 s)"
    )
    print(
        f"random agent, unwrapped env : {med['random_raw']:.3f} s "
        f"(Gymnasium's wrappers: {1e6 * (med['random'] - med['random_raw']) / r:.1f} µs per step)"
    )


if __name__ == "__main__":
    main()
