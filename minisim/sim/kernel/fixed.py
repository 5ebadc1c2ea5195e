"""One fixed policy's run in the compiled loop, and the value figures the tally would give."""

from __future__ import annotations

from typing import Any

import numpy as np

from minisim.model.config import Scenario, for_seed
from minisim.sim.kernel import layout as k
from minisim.sim.kernel.inputs import (
    HEAP,
    RANDOM,
    household,
    parameters,
    state,
    unsupported,
)
from minisim.sim.kernel.loop import STACK, run
from minisim.sim.kernel.rules import total_of

__all__ = ["RANDOM", "fixed_run", "unsupported"]


class HeapOverflow(RuntimeError):
    """The run would queue more than :data:`~minisim.sim.kernel.inputs.HEAP` events at once."""


def stopped_short(code: int) -> Exception:
    """What to raise for a loop that stopped short with ``code`` (its ``OVERFLOW`` slot): a full
    queue (the caller runs SimPy instead), or what the SimPy path raises drawing that duration."""
    if code == k.FULL:
        return HeapOverflow(f"the compiled loop's queue ({HEAP} events) or call stack is full")
    if code == k.EXP_RANGE:
        return OverflowError("math range error")
    return OverflowError("cannot convert float infinity to integer")


def fixed_run(
    scenario: Scenario,
    seed: int,
    policy: tuple[int, ...] | str,
    warmup_ms: int | None = None,
    agent: str = "policy0",
) -> tuple[dict[str, Any], int]:
    """The value figures (:meth:`minisim.measure.tally.Tally.value`) of one robot acting by
    ``policy`` in household ``seed`` of ``scenario``, and the states it was asked to act in
    (a bit mask): what :func:`minisim.runner.policy_value.robot_runs` gives for it. The
    scenario must be one the loop runs (:func:`unsupported` is None).

    ``policy`` :data:`~minisim.sim.kernel.inputs.RANDOM`: the random agent (D-22), drawing
    from the stream of the learner named ``agent`` (its name in the run)."""
    why = unsupported(scenario)
    if why is not None:
        raise ValueError(f"the compiled loop does not run {why}")
    scenario = for_seed(scenario, seed)  # D-30, as Simulation does
    warmup = scenario.metrics.warmup_ms if warmup_ms is None else warmup_ms
    p, q = parameters(scenario, policy, warmup)
    gens, bursts, spans, people = household(scenario, seed, p, q, agent)
    s = state(scenario.model)
    f = np.zeros(k.N_FLOATS, np.float64)
    heap = np.zeros((HEAP, 7), np.int64)
    ops = np.zeros((STACK, 4), np.int64)
    blocks = np.empty((k.N_BLOCKS, k.BLOCK), np.float64)
    run(
        s,
        f,
        p,
        q,
        heap,
        ops,
        blocks,
        gens,
        bursts,
        spans,
        people,
        scenario.duration_ms,
        None,
    )
    if s[k.OVERFLOW]:
        raise stopped_short(int(s[k.OVERFLOW]))
    end = scenario.duration_ms
    samples, rewards = int(s[k.N_SAMPLES]), int(s[k.N_REWARDS])
    sample_sum = float(total_of(f[k.SAMPLE_SUM], f[k.SAMPLE_C]))
    reward_sum = float(total_of(f[k.REWARD_SUM], f[k.REWARD_C]))
    hours = max(0, end - warmup) / 3_600_000
    figures = {
        "wellbeing": sample_sum / samples if samples else None,
        "reward_per_step": reward_sum / rewards if rewards else None,
        "reward_per_hour": reward_sum / hours if hours > 0 else None,
        "failure_share": int(s[k.N_FAILED]) / rewards if rewards else None,
        "steps": rewards,
        "samples": samples,
    }
    return figures, int(s[k.ASKED])


def warm() -> None:
    """Load the compiled loop (a one-second run of the default model): the first run after it
    costs only itself."""
    from minisim.model.config import Scenario
    from minisim.model.spaces import PAPER_POLICY

    fixed_run(Scenario(name="warm", duration_ms=1000), 0, PAPER_POLICY, 0)
