"""The oracle: the best stationary deterministic policy over the 16 perceived states that a
documented search finds, for one scenario, model and sensor.

Method: policy-improvement local search on common random numbers, with restarts.

- The objective of a policy is its mean value over the *search seeds* (``0..K-1``,
  :mod:`minisim.runner.policy_value`): every candidate meets the same K households, so comparing two
  candidates compares paired samples and the noise of the households largely cancels. This is
  the "common random numbers" device of simulation optimisation; without it, a local search over
  8^16 policies would mostly follow noise.
- A *sweep* visits the 16 states in order; in each it evaluates all 8 behaviours with the
  other 15 states fixed (8 evaluations, run in parallel on the executor) and keeps the best,
  the current behaviour winning ties. A change is accepted only if it strictly improves the
  objective, so the search cannot cycle; it stops after a sweep that changes nothing: a local
  optimum (no single-state change improves it on the search seeds). Coordinate sweeps accept
  up to 16 improvements per 112 evaluations, where steepest ascent over all 112 single-state
  changes accepts one (measured on the lockdown house: about a third of the evaluations).
- A policy that agrees with an already simulated one on every state that run was asked to act
  in lives exactly that run on that seed (common random numbers): its figures are taken, not
  simulated again (:class:`~minisim.runner.policy_value.KnownRuns`). So an option changing a
  state the current policy never meets on a seed costs nothing there, and a state unasked on
  every seed is skipped (all its behaviours tie, the current one stays). This changes no
  result, only the cost (a policy meets 6 to 10 of the 16 states in the lockdown houses).
- Racing (optional, ``race``; the robustness study uses it, ``minisim oracle`` does not): an
  option is evaluated household by household and goes on to the next only while its mean
  paired difference from the current policy so far is within a margin (``race`` points after
  the first household, halved after each further one, down to a quarter of ``race``). This is
  not exact (an option behind on the first households could be best on average), so it is off
  by default; it saves most of the evaluations of options that lose where the policy lives.
- Restarts from the paper's Fig. 7 policy, the hand rule, any policies given (e.g. the
  learners' greedy policies) and ``random`` uniformly random policies (drawn from the oracle's
  own seed), because the landscape has several local optima; the best end point wins.
- Selection on noise: the winner was chosen *because* it scored well on the search seeds, so
  its search value is biased upward. It is evaluated again, with the restarts' other end points
  and the paper's policy, on *fresh* seeds ``K..K+F-1`` that the search never saw; that value is
  the oracle's value, with its 95 % CI.

The objective is the mean wellbeing after the warm-up (``objective = "wellbeing"``) or the mean
Eq. 9 reward per hour (``"reward"``): the learners maximise discounted reward, not wellbeing, so
a reward-optimal policy that differs from the wellbeing-optimal one is a finding in itself.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from minisim.model.config import Scenario
from minisim.model.spaces import N_ACTIONS, N_STATES, PAPER_POLICY
from minisim.runner import policy_value as ev

Policy = tuple[int, ...]
OBJECTIVES = {"wellbeing": "wellbeing", "reward": "reward_per_hour"}


def _finite(x: float) -> float | None:
    """JSON has no infinities: a search that measured nothing reports None."""
    return x if x == x and abs(x) != float("inf") else None


def random_policies(n: int, seed: int) -> list[Policy]:
    """``n`` uniformly random policies from the oracle's own stream (not the households')."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, 0x0AC1E]))
    return [tuple(int(a) for a in rng.integers(0, N_ACTIONS, N_STATES)) for _ in range(n)]


class Search:
    """One oracle search: the table of evaluations it made, and its history."""

    def __init__(
        self,
        scenario: Scenario,
        seeds: Sequence[int],
        run: Callable[[list[ev.EvalTask]], list[Mapping[str, Any]]],
        *,
        objective: str = "wellbeing",
        warmup_ms: int | None = None,
        on_pass: Callable[[dict[str, Any]], None] | None = None,
        max_passes: int = 20,
        race: float | None = None,
    ) -> None:
        if objective not in OBJECTIVES:
            raise ValueError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
        self.scenario, self.seeds, self.run = scenario, list(seeds), run
        self.figure = OBJECTIVES[objective]
        self.objective = objective
        self.warmup_ms = warmup_ms
        self.table = ev.Table()
        self.on_pass = on_pass
        self.max_passes = max_passes
        #: Racing (None: off): an option scoring more than this below the current policy on
        #: the first search household is not evaluated on the others.
        self.race = race
        self.evaluations = 0

    def _evaluate(self, policies: Sequence[Policy], seeds: Sequence[int] | None = None) -> None:
        seeds = self.seeds if seeds is None else seeds
        unique = list(dict.fromkeys(policies))
        self.evaluations += sum(not self.table.has(p, self.seeds[0]) for p in unique)
        ev.evaluate_into(self.table, self.scenario, unique, seeds, self.run, self.warmup_ms)

    def _raced(self, options: list[Policy], current: Policy) -> list[Policy]:
        """The options worth evaluating on every search household (successive racing): after
        the k-th household, an option goes on only while its mean paired difference from the
        current policy over households 1..k is at least ``-margin_k``, where ``margin_1 =
        race`` and each later margin is half the one before, down to ``race / 4`` (common
        random numbers make the differences of one household a close guide to the mean's)."""
        if self.race is None or len(self.seeds) < 2:
            return options
        alive, margin = list(options), self.race
        for k in range(1, len(self.seeds)):
            self._evaluate(alive, self.seeds[k - 1 : k])
            seen = self.seeds[:k]
            floor = self.table.mean(current, seen, self.figure) - margin
            alive = [
                p for p in alive if p == current or self.table.mean(p, seen, self.figure) >= floor
            ]
            if len(alive) <= 1:
                break
            margin = max(margin / 2, self.race / 4)
        return alive

    def score(self, policy: Policy) -> float:
        return self.table.mean(policy, self.seeds, self.figure)

    def climb(self, start: Policy, label: str) -> dict[str, Any]:
        """Coordinate sweeps from ``start`` to a local optimum; returns the restart's record."""
        current = tuple(start)
        self._evaluate([current])
        history = [{"sweep": 0, "score": self.score(current), "changed": []}]
        for number in range(1, self.max_passes + 1):
            changed = []
            for s in range(N_STATES):
                asked = self.table.asked(current, self.seeds)
                if asked is not None and not asked >> s & 1:
                    # never asked to act in s on these households: every action there lives
                    # exactly the same runs, so all tie and the current one stays
                    continue
                options = []
                for a in range(N_ACTIONS):
                    policy = list(current)
                    policy[s] = a
                    options.append(tuple(policy))
                options = self._raced(options, current)
                self._evaluate(options)
                base = self.score(current)
                # the best action in s, others fixed; a tie keeps the current action
                best = max(options, key=lambda p: (self.score(p), p == current))
                if self.score(best) > base:
                    changed.append(
                        {
                            "state": s,
                            "from": current[s],
                            "to": best[s],
                            "gain": self.score(best) - base,
                        }
                    )
                    current = best
            record = {"sweep": number, "score": self.score(current), "changed": changed}
            history.append(record)
            if self.on_pass is not None:
                self.on_pass({"restart": label, **record})
            if not changed:
                break
        return {
            "label": label,
            "start": list(start),
            "end": list(current),
            "score": self.score(current),
            "sweeps": len(history) - 1,
            "history": history,
        }


def search(
    scenario: Scenario,
    seeds: Sequence[int],
    fresh_seeds: Sequence[int],
    run: Callable[[list[ev.EvalTask]], list[Mapping[str, Any]]],
    *,
    starts: Sequence[tuple[str, Policy]] = (),
    random_starts: int = 2,
    seed: int = 0,
    objective: str = "wellbeing",
    warmup_ms: int | None = None,
    on_pass: Callable[[dict[str, Any]], None] | None = None,
) -> dict[str, Any]:
    """The whole oracle (module docstring); returns what ``oracle.json`` holds."""
    from minisim.model import policies

    labelled: list[tuple[str, Policy]] = [
        ("paper", PAPER_POLICY),
        ("hand_rule", policies.hand_rule(scenario.model)),
        *[(label, tuple(p)) for label, p in starts],
        *[(f"random{i}", p) for i, p in enumerate(random_policies(random_starts, seed))],
    ]
    unique: dict[Policy, str] = {}
    for label, policy in labelled:  # the hand rule may be the paper's policy: one restart
        unique[policy] = f"{unique[policy]} = {label}" if policy in unique else label
    run_search = Search(
        scenario, seeds, run, objective=objective, warmup_ms=warmup_ms, on_pass=on_pass
    )
    restarts = [run_search.climb(policy, label) for policy, label in unique.items()]
    best = max(restarts, key=lambda r: (r["score"], [-a for a in r["end"]]))
    winner = tuple(best["end"])
    # Fresh households: the winner, every restart's end point, the paper's policy.
    finalists = [("oracle", winner), ("paper", PAPER_POLICY)]
    for r in restarts:
        if tuple(r["end"]) not in {p for _, p in finalists}:
            finalists.append((f"{r['label']} end", tuple(r["end"])))
    fresh = ev.Table()
    ev.evaluate_into(fresh, scenario, [p for _, p in finalists], fresh_seeds, run, warmup_ms)
    compared = ev.compare(fresh, finalists, list(fresh_seeds))
    return {
        "objective": objective,
        "policy": policies.to_table(winner),
        "policy_indices": list(winner),
        "search_value": _finite(run_search.score(winner)),
        "value": compared[0][OBJECTIVES[objective]],
        "fresh": compared,
        "seeds": list(seeds),
        "fresh_seeds": list(fresh_seeds),
        "evaluations": run_search.evaluations,
        "restarts": restarts,
        "agreement_with_paper": sum(a == b for a, b in zip(winner, PAPER_POLICY, strict=True)),
    }
