"""Per-call cost of the learners on a 16x8 table (the robot's size), in microseconds.

Run from the repository root: ``python -m benchmarks.bench_learners [--steps 20000] [--repeats 5]``.

The stream is 20 000 transitions of a fixed random MDP (16 states x 8 actions, 4 possible next
states per pair, noisy rewards) along one trajectory (each s is the previous s2, as for the robot),
with uniformly random actions: the regime of the paper's schedule, where T(s) stays >= 13.5 and
behaviour is close to uniform. Each figure is the median over ``repeats`` fresh runs; the ratios
are against one-step Q-learning measured in the same process. The last rows are
* the worst case for Q(λ): actions always greedy, so the Watkins cut never fires and up to all
  128 pairs carry a trace;
* one robot step in the shared protocol (D-13): Dyna-Q+ selects, the three learners update.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import numpy as np

from minisim.learners import (
    Boltzmann,
    DynaQPlus,
    InverseCount,
    QLambda,
    QLearning,
    TabularLearner,
)

N_STATES, N_ACTIONS, N_NEXT = 16, 8, 4
Stream = tuple[list[int], list[int], list[float], list[int]]


def make_mdp(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Successor table (s, a, 4) and mean reward (s, a) of a fixed random MDP."""
    rng = np.random.default_rng(seed)
    succ = np.array(
        [
            [rng.choice(N_STATES, N_NEXT, replace=False) for _ in range(N_ACTIONS)]
            for _ in range(N_STATES)
        ]
    )
    return succ, rng.normal(0.0, 1.0, (N_STATES, N_ACTIONS))


def make_stream(steps: int, seed: int) -> Stream:
    """One trajectory of random actions through the MDP, as plain Python lists."""
    succ, mean_r = make_mdp(seed)
    rng = np.random.default_rng(seed + 1)
    actions = rng.integers(N_ACTIONS, size=steps)
    picks = rng.integers(N_NEXT, size=steps)
    noise = rng.normal(0.0, 0.3, size=steps)
    states = [int(rng.integers(N_STATES))]
    rewards = []
    for t in range(steps):
        s, a = states[-1], int(actions[t])
        rewards.append(float(mean_r[s, a] + noise[t]))
        states.append(int(succ[s, a, picks[t]]))
    return states[:-1], actions.tolist(), rewards, states[1:]


def factories(seed: int) -> dict[str, Callable[[], TabularLearner]]:
    common = dict(gamma=0.8, step_size=InverseCount(), exploration=Boltzmann())

    def rng() -> np.random.Generator:
        return np.random.default_rng(seed)

    return {
        "Q-learning": lambda: QLearning(N_STATES, N_ACTIONS, rng=rng(), **common),
        "Q(lambda)": lambda: QLambda(N_STATES, N_ACTIONS, rng=rng(), lam=0.8, **common),
        "Dyna-Q+ (n=10)": lambda: DynaQPlus(N_STATES, N_ACTIONS, rng=rng(), **common),
    }


def time_updates(make: Callable[[], TabularLearner], stream: Stream) -> tuple[float, object]:
    learner = make()
    update = learner.update
    t0 = time.perf_counter()
    for s, a, r, s2 in zip(*stream, strict=True):
        update(s, a, r, s2)
    return (time.perf_counter() - t0) / len(stream[0]) * 1e6, learner


def time_selects(learner: TabularLearner, states: list[int]) -> float:
    select = learner.select
    t0 = time.perf_counter()
    for s in states:
        select(s)
    return (time.perf_counter() - t0) / len(states) * 1e6


def time_greedy_q_lambda(steps: int, seed: int) -> tuple[float, float]:
    """µs per Q(λ) update when every action is greedy (no cut), and the mean live traces."""
    succ, mean_r = make_mdp(seed)
    rng = np.random.default_rng(seed + 2)
    picks = rng.integers(N_NEXT, size=steps).tolist()
    noise = rng.normal(0.0, 0.3, size=steps).tolist()
    learner = QLambda(
        N_STATES,
        N_ACTIONS,
        gamma=0.8,
        step_size=InverseCount(),
        exploration=Boltzmann(),
        rng=np.random.default_rng(seed),
        lam=0.8,
    )
    succ_l, mean_l = succ.tolist(), mean_r.tolist()
    s, live, elapsed = 0, [], 0.0
    for t in range(steps):
        a = learner.greedy(s)
        s2 = succ_l[s][a][picks[t]]
        r = mean_l[s][a] + noise[t]
        t0 = time.perf_counter()
        learner.update(s, a, r, s2)
        elapsed += time.perf_counter() - t0
        if t % 16 == 0:
            live.append(np.count_nonzero(learner.traces))
        s = s2
    return elapsed / steps * 1e6, float(np.mean(live))


def time_robot_steps(steps: int, seed: int) -> float:
    """Seconds for ``steps`` shared-protocol steps: Dyna-Q+ selects, all three learners update."""
    succ, mean_r = make_mdp(seed)
    rng = np.random.default_rng(seed + 3)
    picks = rng.integers(N_NEXT, size=steps).tolist()
    noise = rng.normal(0.0, 0.3, size=steps).tolist()
    succ_l, mean_l = succ.tolist(), mean_r.tolist()
    made = {name: make() for name, make in factories(seed).items()}
    actor = made["Dyna-Q+ (n=10)"]
    updates = [learner.update for learner in made.values()]
    s = 0
    t0 = time.perf_counter()
    for t in range(steps):
        a = actor.select(s)
        s2 = succ_l[s][a][picks[t]]
        r = mean_l[s][a] + noise[t]
        for update in updates:
            update(s, a, r, s2)
        s = s2
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    stream = make_stream(args.steps, args.seed)
    results: dict[str, tuple[float, float]] = {}
    for name, make in factories(args.seed).items():
        upd, sel = [], []
        for _ in range(args.repeats):
            u, learner = time_updates(make, stream)
            upd.append(u)
            sel.append(time_selects(learner, stream[0]))
        results[name] = statistics.median(upd), statistics.median(sel)

    base_u, base_s = results["Q-learning"]
    print(
        f"{args.steps} transitions, {N_STATES}x{N_ACTIONS} table, "
        f"median of {args.repeats} runs (µs per call)"
    )
    print(f"{'learner':<16}{'update':>9}{'x QL':>7}{'select':>9}{'x QL':>7}")
    for name, (u, s) in results.items():
        print(f"{name:<16}{u:>9.2f}{u / base_u:>7.2f}{s:>9.2f}{s / base_s:>7.2f}")

    greedy = [time_greedy_q_lambda(args.steps, args.seed) for _ in range(args.repeats)]
    g_u = statistics.median(u for u, _ in greedy)
    print(
        f"Q(lambda) worst case, greedy actions: {g_u:.2f} µs/update "
        f"({g_u / base_u:.2f} x QL), {greedy[0][1]:.1f} live traces on average"
    )
    robot = statistics.median(time_robot_steps(args.steps, args.seed) for _ in range(args.repeats))
    print(
        f"shared protocol, {args.steps} steps (1 select + 3 updates): {robot * 1e3:.0f} ms "
        f"({robot / args.steps * 1e6:.1f} µs per step)"
    )


if __name__ == "__main__":
    main()
