"""Sutton & Barto's mazes (2nd ed. §8.2-8.3) run on the generic learners, as a check that the
planning machinery does what the textbook says it does.

Grid 6 x 9, actions up/down/left/right, a move into a wall or off the grid leaves the agent in
place, reward 1 on entering the goal (terminal, back to the start) and 0 otherwise, γ = 0.95,
ε-greedy with ε = 0.1 (ties broken at random). Dyna-Q is ``DynaQPlus(lam=0, min_samples=1,
kappa=0)``: one-step real update, deterministic model, uniform planning.

Thresholds come from two exact figures, computed in :func:`eps_greedy_steps`: the expected episode
length when an ε-greedy agent already follows a shortest path (Dyna maze 15.9 for the 14-step
path and 17.9 for a 16-step one; shortcut maze 17.9 for the old 16-step path and 11.3 for the
10-step shortcut). Every check is on fixed seeds and averages over them; the margins to the
measured values are noted at each assertion.
"""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from minisim.learners import Constant, DynaQPlus, EpsilonGreedy

ROWS, COLS = 6, 9
MOVES = ((-1, 0), (1, 0), (0, -1), (0, 1))
EPSILON, GAMMA = 0.1, 0.95

DYNA_WALLS = [(1, 2), (2, 2), (3, 2), (4, 5), (0, 7), (1, 7), (2, 7)]
DYNA_START, DYNA_GOAL = (2, 0), (0, 8)
SHORTCUT_START, SHORTCUT_GOAL = (5, 3), (0, 8)
SHORTCUT_BEFORE = [(3, c) for c in range(1, 9)]  # opening at the left end (column 0)
SHORTCUT_AFTER = [(3, c) for c in range(1, 8)]  # ... and now at the right end (column 8)


class Maze:
    """A grid world as a transition table over states ``row * COLS + col``."""

    def __init__(self, start, goal, walls):
        self.start = start[0] * COLS + start[1]
        self.goal = goal[0] * COLS + goal[1]
        self.set_walls(walls)

    def set_walls(self, walls):
        walls = set(walls)
        self.next = []
        for r in range(ROWS):
            for c in range(COLS):
                row = []
                for dr, dc in MOVES:
                    r2, c2 = r + dr, c + dc
                    inside = 0 <= r2 < ROWS and 0 <= c2 < COLS and (r2, c2) not in walls
                    row.append(r2 * COLS + c2 if inside else r * COLS + c)
                self.next.append(row)

    def shortest_path(self) -> int:
        dist = {self.start: 0}
        queue = deque([self.start])
        while queue:
            s = queue.popleft()
            for s2 in self.next[s]:
                if s2 not in dist:
                    dist[s2] = dist[s] + 1
                    queue.append(s2)
        return dist[self.goal]

    def greedy_path(self, learner, cap=200) -> int | None:
        """Length of the greedy (lowest-index ties) walk from the start, None if it loops."""
        s = self.start
        for k in range(1, cap + 1):
            s = self.next[s][learner.greedy(s)]
            if s == self.goal:
                return k
        return None


def eps_greedy_steps(maze: Maze, eps: float = EPSILON) -> float:
    """Expected steps per episode of ε-greedy around a shortest path (ties split evenly)."""
    n = ROWS * COLS
    dist = np.full(n, np.inf)
    dist[maze.goal] = 0
    for _ in range(n):  # Bellman-Ford on unit costs
        for s in range(n):
            if s != maze.goal:
                dist[s] = min(dist[s], 1 + min(dist[s2] for s2 in maze.next[s]))
    a = np.eye(n)
    for s in range(n):
        if s == maze.goal or not np.isfinite(dist[s]):
            continue
        succ = maze.next[s]
        best = min(dist[s2] for s2 in succ)
        ties = [s2 for s2 in succ if dist[s2] == best]
        for s2 in succ:
            a[s, s2] -= eps / 4
        for s2 in ties:
            a[s, s2] -= (1 - eps) / len(ties)
    b = np.array([0.0 if s == maze.goal or not np.isfinite(dist[s]) else 1.0 for s in range(n)])
    return float(np.linalg.solve(a, b)[maze.start])


def dyna(
    planning_steps, seed, *, alpha=0.1, kappa=0.0, plan_untried=False, planning_choice="uniform"
):
    return DynaQPlus(
        ROWS * COLS,
        4,
        gamma=GAMMA,
        step_size=Constant(alpha),
        exploration=EpsilonGreedy(EPSILON),
        rng=np.random.default_rng(seed),
        lam=0.0,
        planning_steps=planning_steps,
        min_samples=1,
        kappa=kappa,
        plan_untried=plan_untried,
        planning_choice=planning_choice,
    )


def run_episode(maze: Maze, learner) -> int:
    s, steps = maze.start, 0
    while True:
        a = learner.select(s)
        s2 = maze.next[s][a]
        steps += 1
        if s2 == maze.goal:
            learner.update(s, a, 1.0, s2, terminal=True)
            return steps
        learner.update(s, a, 0.0, s2)
        s = s2


def test_maze_geometry():
    assert Maze(DYNA_START, DYNA_GOAL, DYNA_WALLS).shortest_path() == 14  # as in Figure 8.2
    assert Maze(SHORTCUT_START, SHORTCUT_GOAL, SHORTCUT_BEFORE).shortest_path() == 16
    assert Maze(SHORTCUT_START, SHORTCUT_GOAL, SHORTCUT_AFTER).shortest_path() == 10
    assert eps_greedy_steps(Maze(DYNA_START, DYNA_GOAL, DYNA_WALLS)) == pytest.approx(15.88, 0.01)


# -- Figure 8.2: the Dyna maze --------------------------------------------------------------

DYNA_SEEDS = range(100, 110)


def dyna_maze_runs(planning_steps, episodes, planning_choice="uniform"):
    """Steps per episode and greedy path length after each episode, per seed."""
    steps, greedy = [], []
    for seed in DYNA_SEEDS:
        maze = Maze(DYNA_START, DYNA_GOAL, DYNA_WALLS)
        learner = dyna(planning_steps, seed, planning_choice=planning_choice)
        s_row, g_row = [], []
        for _ in range(episodes):
            s_row.append(run_episode(maze, learner))
            g_row.append(maze.greedy_path(learner))
        steps.append(s_row)
        greedy.append(g_row)
    return np.array(steps), greedy


@pytest.fixture(scope="module")
def planning_50():
    return dyna_maze_runs(50, 10)


@pytest.fixture(scope="module")
def planning_0():
    return dyna_maze_runs(0, 40)


@pytest.mark.slow
def test_dyna_q_with_planning_is_near_shortest_from_episode_3(planning_50):
    steps, greedy = planning_50
    # Measured: 17.9 averaged over episodes 3-10 and 10 seeds; floor 15.9 (14-step path under
    # ε = 0.1), 17.9 for seeds that settle on a 16-step path first.
    assert steps[:, 2:].mean() < 20.0
    # After episode 3 every seed's greedy walk reaches the goal in at most 18 steps (measured:
    # three seeds at 14, six at 16, one at 18; mean 15.6).
    after_3 = [g[2] for g in greedy]
    assert all(g is not None and g <= 18 for g in after_3)
    assert np.mean(after_3) <= 16.5


@pytest.mark.slow
def test_planning_choice_boltzmann_also_plans_the_maze_in_three_episodes():
    # D-17's other option: a random observed state, then its action by the agent's own
    # exploration (here ε-greedy, ties at random) among the actions tried there. Measured:
    # 17.7 steps on average over episodes 3-10 (uniform: 17.9); greedy walks after episode 3
    # of 14-18 steps (mean 15.6), as with uniform planning.
    steps, greedy = dyna_maze_runs(50, 10, "boltzmann")
    assert steps[:, 2:].mean() < 20.0
    after_3 = [g[2] for g in greedy]
    assert all(g is not None and g <= 18 for g in after_3)
    assert np.mean(after_3) <= 16.5


@pytest.mark.slow
def test_dyna_q_without_planning_needs_about_25_episodes(planning_0, planning_50):
    steps, greedy = planning_0
    # Episode 5: measured 359 steps on average against 17.7 with n = 50.
    assert steps[:, 4].mean() > 5 * planning_50[0][:, 4].mean()
    assert all(g[4] is None for g in greedy)  # no greedy path to the goal yet (measured: none)
    # Episodes 30-40: measured 18.0 on average (floor 15.9); every greedy walk reaches the goal in
    # at most 16 steps after episode 30 (measured: first after episodes 19-28, 23 on average).
    assert steps[:, 29:].mean() < 20.0
    assert all(g[29] is not None and g[29] <= 16 for g in greedy)


# -- Figure 8.5: the shortcut maze ----------------------------------------------------------

SHORTCUT_SEEDS = range(200, 205)
TOTAL_STEPS, SWITCH_AT = 6000, 3000


def shortcut_run(learner):
    """Cumulative reward per step and (end step, length) of every episode."""
    maze = Maze(SHORTCUT_START, SHORTCUT_GOAL, SHORTCUT_BEFORE)
    s, length, reward = maze.start, 0, 0
    cumulative, episodes = [], []
    for t in range(TOTAL_STEPS):
        if t == SWITCH_AT:
            maze.set_walls(SHORTCUT_AFTER)
        a = learner.select(s)
        s2 = maze.next[s][a]
        length += 1
        if s2 == maze.goal:
            learner.update(s, a, 1.0, s2, terminal=True)
            reward += 1
            episodes.append((t, length))
            s, length = maze.start, 0
        else:
            learner.update(s, a, 0.0, s2)
            s = s2
        cumulative.append(reward)
    return np.array(cumulative), episodes


def shortcut_summary(make):
    gained, late = [], []
    for seed in SHORTCUT_SEEDS:
        cumulative, episodes = shortcut_run(make(seed))
        gained.append(cumulative[-1] - cumulative[SWITCH_AT - 1])
        late.append(np.mean([n for t, n in episodes if t >= TOTAL_STEPS - 1000]))
    return np.array(gained), np.array(late)


@pytest.fixture(scope="module")
def shortcut_results():
    # The settings of the book's Figure 8.5 as far as it gives them (n = 50 planning steps,
    # κ = 1e-3); α = 1 suits the deterministic maze. Dyna-Q+ includes the book's footnote
    # (plan_untried): without it the bonus only inflates pairs already tried, and the agent
    # keeps away from the corner it has not explored (see minisim.learners.model.Model).
    dyna_q = shortcut_summary(lambda seed: dyna(50, seed, alpha=1.0))
    dyna_q_plus = shortcut_summary(
        lambda seed: dyna(50, seed, alpha=1.0, kappa=1e-3, plan_untried=True)
    )
    return dyna_q, dyna_q_plus


@pytest.mark.slow
def test_dyna_q_plus_finds_the_shortcut(shortcut_results):
    _, (gained, late) = shortcut_results
    # Without the shortcut no episode is shorter than 16 steps (17.9 on average under ε-greedy);
    # with it, 11.3. Measured over the last 1000 steps: 12.1-13.0 per seed.
    assert (late < 15.0).all()
    assert late.mean() < 14.0


@pytest.mark.slow
def test_dyna_q_does_not_find_the_shortcut(shortcut_results):
    (gained, late), _ = shortcut_results
    assert late.mean() > 16.5  # measured: 17.7-18.4 per seed, the old path's 17.9


@pytest.mark.slow
def test_dyna_q_plus_earns_more_after_the_change(shortcut_results):
    (q_gained, _), (plus_gained, _) = shortcut_results
    # Reward in steps 3000-6000, i.e. the slope of Figure 8.5's curves after the change.
    # Measured: Dyna-Q 164 on average, Dyna-Q+ 206 (+26 %).
    assert plus_gained.mean() > 1.1 * q_gained.mean()
