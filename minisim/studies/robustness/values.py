"""Values of fixed policies in a study's worlds, cached by (world, household, policy).

The value of a policy in a cell is a pure function of the policy, the cell's world (household,
model, sensors), how long and after which warm-up it is measured, and the household's seed
(:mod:`minisim.runner.policy_value`, common random numbers): each (world, seed, policy) is
valued once and kept in the study's ``values.jsonl``, so a greedy policy that stops changing
between checkpoints, or reappears in another seed or learner, costs nothing more. And a policy
that agrees with one already valued on every state that run met lives exactly that run: its
figures are taken without a run (:class:`~minisim.runner.policy_value.KnownRuns`), which is
most of a learner's checkpoints (its greedy policy changes in states it rarely meets).

A policy is 16 behaviour indices, or :data:`RANDOM`: an agent choosing uniformly at random at
every decision from its own stream (D-22), valued alone in its task so its draws never depend
on which policies share the run.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import attrs

from minisim.model.config import Learning, Scenario
from minisim.runner.engine import chunk_for
from minisim.runner.keys import scenario_digest
from minisim.runner.policy_value import (
    CHUNK,
    RANDOM,
    EvalTask,
    EvaluationFailed,
    KnownRuns,
    Policy,
    Table,
    policy_of,
    tasks,
)

VALUES = "values.jsonl"

Run = Callable[[list[Any]], list[Mapping[str, Any]]]


def valuing_scenario(scenario: Scenario) -> Scenario:
    """The world a cell's policies are valued in: its household, model and sensors, for the
    judging duration (``[metrics] judge``, at most the run's), with no learners of its own."""
    metrics = scenario.metrics
    duration = min(scenario.duration_ms, metrics.judge_ms)
    return attrs.evolve(scenario, duration_ms=duration, learning=Learning(), name="")


@attrs.frozen
class ValueTask(EvalTask):
    """An evaluation task that names its world in its row, so the cache can be rebuilt from the
    rows alone."""

    world: str = ""

    def identity(self) -> dict[str, Any]:
        return {**super().identity(), "world": self.world}


class Values:
    """Every (world, seed, policy) valued so far, from the rows of ``values.jsonl``."""

    def __init__(self, rows: Iterable[Mapping[str, Any]] = ()) -> None:
        self._by: dict[tuple[str, int, str], dict[str, Any]] = {}
        self._known: dict[str, KnownRuns] = {}
        for row in rows:
            self.add_row(row)

    def add_row(self, row: Mapping[str, Any]) -> None:
        if row.get("status") != "ok" or "world" not in row:
            return
        world, seed = row["world"], row["seed"]
        known = self._known.setdefault(world, KnownRuns())
        masks = row.get("asked") or [None] * len(row["policies"])
        for digest, figures, mask in zip(row["policies"], row["values"], masks, strict=True):
            self._by[world, seed, digest] = figures
            known.add(policy_of(digest), seed, figures, mask)

    def fill_known(self, world: str, seed: int, policy: Policy) -> bool:
        """Take ``policy``'s figures on ``seed`` from a known run it provably lives (it agrees
        with that run's policy on every state the run met: :class:`KnownRuns`)."""
        known = self._known.get(world)
        hit = None if known is None else known.find(policy, seed)
        if hit is None:
            return False
        figures, mask = hit
        self._by[world, seed, _digest(policy)] = figures
        known.add(policy, seed, figures, mask)
        return True

    def has(self, world: str, seed: int, policy: Policy) -> bool:
        return (world, seed, _digest(policy)) in self._by

    def figures(self, world: str, seed: int, policy: Policy) -> dict[str, Any]:
        return self._by[world, seed, _digest(policy)]

    def series(
        self, world: str, seeds: Sequence[int], policy: Policy, figure: str = "wellbeing"
    ) -> list[float | None]:
        return [self._by[world, s, _digest(policy)][figure] for s in seeds]

    def mean(self, world: str, seeds: Sequence[int], policy: Policy) -> float:
        xs = [x for x in self.series(world, seeds, policy) if x is not None]
        return sum(xs) / len(xs) if xs else float("nan")

    def table(self, world: str, seeds: Sequence[int], policies: Iterable[Policy]) -> Table:
        """A :class:`~minisim.runner.policy_value.Table` of these values (for its
        comparisons)."""
        out = Table()
        for policy in policies:
            for seed in seeds:
                out.set(policy, seed, self.figures(world, seed, policy))
        return out


def _digest(policy: Policy) -> str:
    from minisim.runner.policy_value import policy_digest

    return policy_digest(policy)


def plan(
    values: Values,
    scenario: Scenario,
    policies: Iterable[Policy],
    seeds: Sequence[int],
) -> list[ValueTask]:
    """The tasks valuing what ``values`` lacks of ``policies`` on ``seeds`` (seed-major; the
    random agent alone in its tasks)."""
    world = scenario_digest(scenario)
    unique = list(dict.fromkeys(policies))
    out: list[ValueTask] = []
    for seed in seeds:  # seed-major; per seed what it lacks and cannot take from a known run
        missing = [
            p
            for p in unique
            if not values.has(world, seed, p) and not values.fill_known(world, seed, p)
        ]
        fixed = [p for p in missing if p != RANDOM]
        chunk = chunk_for(scenario, CHUNK)
        for group, size in ((fixed, chunk), ([RANDOM] if RANDOM in missing else [], 1)):
            for t in tasks(scenario, group, [seed], chunk=size):
                out.append(ValueTask(t.key, t.seed, t.scenario, t.policies, t.warmup_ms, world))
    return out


def value_all(
    values: Values,
    scenario: Scenario,
    policies: Iterable[Policy],
    seeds: Sequence[int],
    run: Run,
) -> None:
    """Value ``policies`` on ``seeds`` in ``scenario`` (a :func:`valuing_scenario`), running
    only what is not yet known; ``run(tasks)`` returns their rows (the executor)."""
    todo = plan(values, scenario, policies, seeds)
    if todo:
        for row in run(todo):
            if row.get("status") != "ok":
                raise EvaluationFailed(f"a policy value failed: {row.get('error')}")
            values.add_row(row)


def raced_best(
    values: Values,
    scenario: Scenario,
    candidates: Iterable[Policy],
    seeds: Sequence[int],
    run: Run,
    race: float,
) -> Policy:
    """The candidate with the highest mean value on ``seeds`` (the first of equals), raced
    household by household as the oracle's options are (D-23): after household k a candidate
    goes on only while its mean so far is within margin_k of the best one's (``race``, halved
    after each household, down to ``race / 4``)."""
    world = scenario_digest(scenario)
    alive = list(dict.fromkeys(candidates))
    margin = race
    for k in range(1, len(seeds)):
        if len(alive) <= 1:
            break
        value_all(values, scenario, alive, seeds[k - 1 : k], run)
        seen = seeds[:k]
        top = max(values.mean(world, seen, p) for p in alive)
        alive = [p for p in alive if values.mean(world, seen, p) >= top - margin]
        margin = max(margin / 2, race / 4)
    value_all(values, scenario, alive, seeds, run)
    return max(alive, key=lambda p: values.mean(world, seeds, p))
