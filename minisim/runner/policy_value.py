"""Policy evaluation with common random numbers: what a deterministic policy is worth in a
scenario, and by how much one policy beats another.

The *value* of a policy is the time-weighted mean wellbeing (Eq. 10) after the warm-up
(``[metrics] warmup``, default 1 h), averaged over K households: the seeds ``0..K-1`` of
``minisim run --seed``, so the value of a policy on seed N is what the summary of
``minisim run`` with that policy as a fixed learner reports as ``value.wellbeing``
(:mod:`minisim.measure.value` defines it exactly).

Common random numbers (D-13's twins machinery): all the policies evaluated together on one seed
live in one twins run, one robot each, every robot in its own copy of the household built from
that seed; so they meet the same people and the same perception noise, and draw their behaviour
durations from the same stream (in an order that depends on what they do). Differences between
policies are therefore paired per seed, and their confidence intervals are those of the paired
differences (Student t over the K seeds), much narrower than the unpaired ones.

Work is split into tasks of (seed, a chunk of policies) for the shared executor
(:mod:`minisim.runner.executor`): one process pool or Dask cluster evaluates everything, and a
results file makes long evaluations (the oracle's search) resumable.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from functools import partial
from typing import Any

import attrs

from minisim.measure.metrics import mean_ci
from minisim.model.config import Learner, Scenario
from minisim.model.spaces import N_STATES
from minisim.runner import engine
from minisim.runner.engine import kernel_runs, use_kernel
from minisim.runner.keys import scenario_digest

#: Figures a policy evaluation reports per (policy, seed) (:func:`minisim.measure.value.figures`).
FIGURES = ("wellbeing", "reward_per_step", "reward_per_hour", "failure_share")

#: Policies per task on the SimPy path: one twins run of this many robots (~0.02-0.05 s per
#: robot-day). One, so that a search's step (the few options of one state on one household,
#: fewer still as racing drops them) still makes a task per worker: on 2 cores an oracle took
#: 26 s with 8, 19 s with 4, 18 s with 2; with successive racing (D-23) 14.7 s with 2 and
#: 14.2 s with 1. Where the compiled loop runs the world, tasks hold
#: :data:`minisim.runner.engine.KERNEL_CHUNK` (1.9 s for the same oracle).
CHUNK = 1

#: 16 behaviour indices, or :data:`RANDOM`.
Policy = tuple[int, ...] | str
#: The agent that acts at random at every decision (``kind = "random"``, D-22), valued as a
#: policy is. Its draws come from its learner stream, which depends on its place in the run:
#: value it alone in its tasks (``chunk=1``) for a value that does not depend on its company.
RANDOM = "random"


_LETTERS = "0123456789abcdefghijklmnopqrstuvwxyz"


def policy_digest(policy: Sequence[int] | str) -> str:
    """A policy as 16 letters (one per state: its behaviour's index), or ``"random"``."""
    if policy == RANDOM:
        return RANDOM
    return "".join(_LETTERS[a] for a in policy)


def policy_of(digest: str) -> Policy:
    """The policy a digest names (the inverse of :func:`policy_digest`)."""
    return RANDOM if digest == RANDOM else tuple(_LETTERS.index(c) for c in digest)


class KnownRuns:
    """The runs already made on each seed, indexed by the states each was asked to act in:
    a policy that agrees with one of them on every such state lives exactly that run on that
    seed (common random numbers: the same decisions in the same order), so its figures are
    known without simulating it. The random agent has no such states and is never matched."""

    def __init__(self) -> None:
        #: seed -> states mask -> the policy's actions in those states -> (figures, mask)
        self._by: dict[int, dict[int, dict[tuple[int, ...], tuple[Any, int]]]] = {}
        self._bits: dict[int, tuple[int, ...]] = {}

    def _restrict(self, policy: tuple[int, ...], mask: int) -> tuple[int, ...]:
        bits = self._bits.get(mask)
        if bits is None:
            bits = self._bits[mask] = tuple(s for s in range(N_STATES) if mask >> s & 1)
        return tuple(policy[s] for s in bits)

    def add(self, policy: Policy, seed: int, figures: Any, mask: int | None) -> None:
        if mask is None or not isinstance(policy, tuple):
            return
        runs = self._by.setdefault(seed, {}).setdefault(mask, {})
        runs.setdefault(self._restrict(policy, mask), (figures, mask))

    def find(self, policy: Policy, seed: int) -> tuple[Any, int] | None:
        """(figures, mask) of a known run ``policy`` lives on ``seed``, or None."""
        if not isinstance(policy, tuple):
            return None
        for mask, runs in self._by.get(seed, {}).items():
            hit = runs.get(self._restrict(policy, mask))
            if hit is not None:
                return hit
        return None


def fixed_learners(policies: Sequence[Policy]) -> tuple[tuple[str, Learner], ...]:
    """The learner table of a twins run evaluating ``policies``: one fixed agent each (a
    random one for :data:`RANDOM`)."""
    return tuple(
        (
            f"policy{i}",
            Learner(kind="random") if p == RANDOM else Learner(kind="fixed", policy=tuple(p)),
        )
        for i, p in enumerate(policies)
    )


def evaluation_scenario(scenario: Scenario, policies: Sequence[Policy]) -> Scenario:
    """``scenario`` with the policies as fixed agents, one robot each (twins mode)."""
    learners = fixed_learners(policies)
    learning = attrs.evolve(
        scenario.learning, mode="twins", acting=learners[0][0], learners=learners
    )
    return attrs.evolve(scenario, learning=learning)


@attrs.frozen
class EvalTask:
    """One seed of a chunk of policies, as a task of the shared executor."""

    key: str
    seed: int
    scenario: Scenario
    policies: tuple[Policy, ...]
    warmup_ms: int | None = None

    def identity(self) -> dict[str, Any]:
        return {
            "run": self.key,
            "seed": self.seed,
            "policies": [policy_digest(p) for p in self.policies],
        }

    def __call__(self) -> dict[str, Any]:
        row = self.identity()
        try:
            values, asked = robot_runs(
                evaluation_scenario(self.scenario, self.policies), self.seed, self.warmup_ms
            )
        except Exception as exc:
            from minisim.runner.executor import error_fields

            row.update(error_fields(exc))
            return row
        row.update(
            status="ok",
            error=None,
            values=[values[f"policy{i}"] for i in range(len(self.policies))],
            asked=[asked[f"policy{i}"] for i in range(len(self.policies))],
        )
        return row


def robot_values(
    scenario: Scenario, seed: int, warmup_ms: int | None = None
) -> dict[str, dict[str, Any]]:
    """Each robot's value figures (:mod:`minisim.measure.value`) after a run of ``scenario``
    with no outputs: what :func:`minisim.runner.execute` reports as ``values``, without the
    summary, the trace and the judging, so valuing policies never imports the run it judges."""
    return robot_runs(scenario, seed, warmup_ms)[0]


def robot_runs(
    scenario: Scenario, seed: int, warmup_ms: int | None = None, engine: str = "auto"
) -> tuple[dict[str, dict[str, Any]], dict[str, int | None]]:
    """:func:`robot_values`, and per robot the states its fixed agent was asked to act in, as
    a bit mask (bit ``s`` for state ``s``; None for a learner): a policy differing only in other
    states lives exactly the same run on this seed.

    ``engine``: ``"kernel"`` runs fixed policies in the compiled loop (:mod:`minisim.sim.kernel`,
    the same figures to the bit) where it can, ``"simpy"`` never, ``"auto"``
    (:func:`minisim.runner.engine.use_kernel`) where it pays."""
    if use_kernel(engine) and (fast := kernel_runs(scenario, seed, warmup_ms)) is not None:
        return fast
    return simpy_runs(scenario, seed, warmup_ms)


def simpy_runs(
    scenario: Scenario, seed: int, warmup_ms: int | None = None
) -> tuple[dict[str, dict[str, Any]], dict[str, int | None]]:
    """:func:`robot_runs` on the SimPy path (the reference the compiled loop is tested
    against), whatever the engine."""
    from minisim.measure.value import value_figures
    from minisim.sim.simulation import Simulation

    sim = Simulation(scenario, seed, warmup_ms=warmup_ms)
    result = sim.run()
    warmup = scenario.metrics.warmup_ms if warmup_ms is None else warmup_ms
    values, asked = {}, {}
    for name, robot in result.robots.items():
        values[name] = value_figures(robot.tally, warmup, result.sim_ms)
        robot.tally.close()  # its series' temporary files
        agent = sim.worlds[name].learners[0][1]
        flags = getattr(agent, "asked", None)
        asked[name] = None if flags is None else sum(1 << s for s, f in enumerate(flags) if f)
    return values, asked


def tasks(
    scenario: Scenario,
    policies: Sequence[Policy],
    seeds: Sequence[int],
    warmup_ms: int | None = None,
    chunk: int = CHUNK,
) -> list[EvalTask]:
    """The tasks evaluating ``policies`` on ``seeds`` (seed-major, so a partial result covers
    every policy on the first seeds). A task's key is a digest of the scenario, the seed, the
    warm-up and its chunk of policies."""
    base = scenario_digest(scenario)
    chunks = [tuple(policies[i : i + chunk]) for i in range(0, len(policies), chunk)]
    out = []
    for seed in seeds:
        for part in chunks:
            text = f"{base}:{seed}:{warmup_ms}:" + ",".join(policy_digest(p) for p in part)
            key = "eval-" + hashlib.sha256(text.encode()).hexdigest()[:16]
            out.append(EvalTask(key, seed, scenario, part, warmup_ms))
    return out


class EvaluationFailed(RuntimeError):
    """A task of an evaluation raised in its worker (the row's error says what): the command
    reports it and exits 1, keeping the evaluations written so far."""


class Table:
    """Per (policy, seed) figures gathered from task rows: the raw material of every comparison."""

    def __init__(self) -> None:
        self._by: dict[tuple[Policy, int], dict[str, Any]] = {}
        self._asked: dict[tuple[Policy, int], int] = {}
        self.known = KnownRuns()

    def add_row(self, row: Mapping[str, Any], task: EvalTask) -> None:
        if row.get("status") != "ok":
            raise EvaluationFailed(f"a policy evaluation failed: {row.get('error')}")
        masks = row.get("asked") or [None] * len(task.policies)
        for policy, figures, mask in zip(task.policies, row["values"], masks, strict=True):
            self.set(policy, task.seed, figures, mask)

    def fill_known(self, policy: Policy, seed: int) -> bool:
        """Take ``policy``'s figures on ``seed`` from a known run it provably lives
        (:class:`KnownRuns`); False if there is none."""
        hit = self.known.find(policy, seed)
        if hit is None:
            return False
        self._by[policy, seed], self._asked[policy, seed] = hit
        return True

    def asked(self, policy: Policy, seeds: Sequence[int]) -> int | None:
        """The states ``policy`` was asked to act in on any of ``seeds`` (a bit mask), or None
        if a row did not say (rows written before it was recorded)."""
        mask = 0
        for s in seeds:
            m = self._asked.get((policy, s))
            if m is None:
                return None
            mask |= m
        return mask

    def set(
        self, policy: Policy, seed: int, figures: Mapping[str, Any], asked: int | None = None
    ) -> None:
        self._by[policy, seed] = dict(figures)
        if asked is not None:
            self._asked[policy, seed] = asked
            self.known.add(policy, seed, self._by[policy, seed], asked)

    def has(self, policy: Policy, seed: int) -> bool:
        return (policy, seed) in self._by

    def series(self, policy: Policy, seeds: Sequence[int], figure: str = "wellbeing") -> list:
        return [self._by[policy, s][figure] for s in seeds]

    def mean(self, policy: Policy, seeds: Sequence[int], figure: str = "wellbeing") -> float:
        xs = [x for x in self.series(policy, seeds, figure) if x is not None]
        return sum(xs) / len(xs) if xs else -math.inf


def evaluate_into(
    table: Table,
    scenario: Scenario,
    policies: Iterable[Policy],
    seeds: Sequence[int],
    run: Callable[[list[EvalTask]], list[Mapping[str, Any]]],
    warmup_ms: int | None = None,
    chunk: int = CHUNK,
) -> None:
    """Evaluate the policies the table does not yet hold on ``seeds``; ``run(tasks)`` returns
    their rows (the executor, with a results file, or :func:`run_here`). ``chunk=1`` for
    :data:`RANDOM`, whose draws depend on its place in a task."""
    policies = list(dict.fromkeys(policies))
    if chunk == CHUNK and RANDOM not in policies:  # several per task where the loop runs them
        chunk = engine.chunk_for(scenario, chunk)
    plan: list[EvalTask] = []
    for seed in seeds:  # seed-major; per seed only the policies it lacks and cannot infer
        todo = [p for p in policies if not table.has(p, seed) and not table.fill_known(p, seed)]
        plan += tasks(scenario, todo, [seed], warmup_ms, chunk)
    if not plan:
        return
    by_key = {t.key: t for t in plan}
    for row in run(plan):
        if row["run"] in by_key:
            table.add_row(row, by_key[row["run"]])


def run_here(plan: Sequence[EvalTask]) -> list[dict[str, Any]]:
    """Run the tasks in this process, in order (tests, small evaluations), in the compiled
    loop if there are enough of them to pay for loading it (:func:`engine.prepare`)."""
    engine.prepare(sum(len(task.policies) for task in plan))
    return [task() for task in plan]


def _run_until(plan: Sequence[EvalTask], should_stop: Callable[[], bool]) -> list[dict[str, Any]]:
    """:func:`run_here`, asking ``should_stop()`` before each task (its rows so far)."""
    engine.prepare(sum(len(task.policies) for task in plan))
    rows = []
    for task in plan:
        if should_stop():
            break
        rows.append(task())
    return rows


def compare(
    table: Table,
    labelled: Sequence[tuple[str, Policy]],
    seeds: Sequence[int],
    reference: int = 0,
    *,
    unpaired: bool = True,
) -> list[dict[str, Any]]:
    """One row per policy: each figure's mean and 95 % CI over the seeds, and the paired
    difference of the value against the ``reference`` policy with its CI (beside the unpaired
    CI of the same difference, to show what pairing gains, unless ``unpaired`` is False:
    Welch's fractional degrees of freedom load ``scipy.special``, a tenth of a second that one
    run's judging, which reports only the paired figures, does without)."""
    ref_policy = labelled[reference][1]
    ref = table.series(ref_policy, seeds)
    rows = []
    for label, policy in labelled:
        entry: dict[str, Any] = {"label": label, "policy": list(policy)}
        for figure in FIGURES:
            mean, ci = mean_ci(table.series(policy, seeds, figure))
            entry[figure] = {"mean": _float(mean), "ci": [_float(x) for x in ci]}
        own = table.series(policy, seeds)
        diffs = [a - b for a, b in zip(own, ref, strict=True) if a is not None and b is not None]
        mean, ci = mean_ci(diffs)
        entry["vs_reference"] = {
            "reference": labelled[reference][0],
            "mean": _float(mean),
            "paired_ci": [_float(x) for x in ci],
        }
        if unpaired:
            entry["vs_reference"]["unpaired_ci"] = [_float(x) for x in unpaired_ci(own, ref)]
        entry["per_seed"] = own
        rows.append(entry)
    return rows


def _float(x: object) -> float | None:
    return None if x is None else float(x)


def unpaired_ci(a: Sequence[float], b: Sequence[float]) -> tuple[float | None, float | None]:
    """Welch's 95 % CI of mean(a) - mean(b), ignoring that the samples are paired."""
    xs = [x for x in a if x is not None]
    ys = [y for y in b if y is not None]
    if len(xs) < 2 or len(ys) < 2:
        return None, None
    from minisim.measure.t_quantiles import t975  # scipy.special, not scipy.stats

    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    vx = sum((x - mx) ** 2 for x in xs) / (len(xs) - 1) / len(xs)
    vy = sum((y - my) ** 2 for y in ys) / (len(ys) - 1) / len(ys)
    se = math.sqrt(vx + vy)
    if se == 0:
        return mx - my, mx - my
    dof = (vx + vy) ** 2 / (vx**2 / (len(xs) - 1) + vy**2 / (len(ys) - 1))
    half = t975(dof) * se
    return mx - my - half, mx - my + half


# --------------------------------------------------------------------------------------------
# Judging a run's learners: the value of their greedy policies, and regret against an oracle


def heldout_seeds(seed: int, n: int, weekly: bool = False) -> list[int]:
    """The households a run with ``seed`` judges its learners on: ``n`` 63-bit seeds spawned
    from ``SeedSequence([seed, 0x4E1D])``, so they are never the run's own household and never
    the small seeds ``0..K-1`` that ``evaluate`` and the oracle's search use. ``weekly`` (a
    household starting by seed, D-30): their start days spread over the week (D-31)."""
    import numpy as np

    from minisim.model.config import spread_over_week

    children = np.random.SeedSequence([seed, 0x4E1D]).spawn(n)
    seeds = [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]
    return list(spread_over_week(seeds)) if weekly else seeds


def judge(
    scenario: Scenario,
    seed: int,
    greedy: Mapping[str, Sequence[int]],
    oracle_policy: Sequence[int] | None = None,
    tied: Mapping[str, Sequence[int]] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> dict[str, dict[str, Any]] | None:
    """Per learner: ``greedy_value`` (mean and 95 % CI of its greedy policy's value over the
    held-out households) and, given the oracle's policy, ``regret`` (the paired difference
    oracle − greedy on the same households, with its CI) and ``oracle_agreement`` (of 16).
    Empty when ``[metrics] judge_households`` is 0. ``should_stop`` is asked before each
    household's run: once it is true the judging ends there and gives None (a figure of some
    households would read as one of all)."""
    metrics = scenario.metrics
    if metrics.judge_households <= 0 or not greedy:
        return {}
    duration = min(scenario.duration_ms, metrics.judge_ms)
    warmup = min(metrics.warmup_ms, duration // 2)
    world = attrs.evolve(scenario, duration_ms=duration)
    seeds = heldout_seeds(seed, metrics.judge_households, scenario.start_day == "by_seed")
    labelled = [(lid, tuple(p)) for lid, p in greedy.items()]
    if oracle_policy is not None:
        labelled.insert(0, ("oracle", tuple(oracle_policy)))
    table = Table()
    run = run_here if should_stop is None else partial(_run_until, should_stop=should_stop)
    evaluate_into(table, world, [p for _, p in labelled], seeds, run, warmup)
    if should_stop is not None and should_stop():
        return None
    rows = {r["label"]: r for r in compare(table, labelled, seeds, unpaired=False)}
    out = {}
    for lid, policy in greedy.items():
        row = rows[lid]
        entry: dict[str, Any] = {
            "greedy_value": row["wellbeing"],
            "judged_on": {
                "households": len(seeds),
                "seconds": duration / 1000,
                "warmup_seconds": warmup / 1000,
            },
        }
        if oracle_policy is not None:
            d = row["vs_reference"]
            entry["regret"] = {
                "mean": None if d["mean"] is None else -d["mean"],
                "ci": [None if x is None else -x for x in reversed(d["paired_ci"])],
            }
            # A tied state agrees with nothing, as in policy_agreement (docs/model.md §9).
            ties = set((tied or {}).get(lid, ()))
            entry["oracle_agreement"] = sum(
                a == b and s not in ties
                for s, (a, b) in enumerate(zip(policy, oracle_policy, strict=True))
            )
        out[lid] = entry
    return out
