"""Which engine runs fixed policies and untraced learning runs: the SimPy path, or the
compiled loop that gives the same figures to the bit (:mod:`minisim.sim.kernel`) and costs
~0.4 s to load once."""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # importing this module stays cheap: the command line checks the variable
    from minisim.model.config import Scenario

#: Policy runs from which an evaluation run in this process (not handed to workers, which
#: have it preloaded) loads the compiled loop (~0.4 s,
#: saving ~25 ms per policy-day): an oracle's search or a study's, not one run's judging (at
#: most four households x (three learners + the oracle)).
KERNEL_PAYS = 24

#: What chooses the engine of fixed-policy runs and untraced learning runs for the whole
#: process (``simpy``, ``kernel`` or ``auto``), over what the caller asked: to check a result
#: against the reference path.
ENGINE_VARIABLE = "MINISIM_ENGINE"
ENGINES = ("auto", "kernel", "simpy")


def variable_error() -> str | None:
    """What is wrong with :data:`ENGINE_VARIABLE` in this process's environment, or None: the
    command line checks it before any work (a bad value is bad input, not a failed task)."""
    chosen = os.environ.get(ENGINE_VARIABLE)
    if chosen and chosen not in ENGINES:
        return (
            f"{ENGINE_VARIABLE}={chosen!r}: expected one of {', '.join(ENGINES)} (the engine of "
            "fixed-policy and untraced learning runs; unset it for auto)"
        )
    return None


def use_kernel(engine: str = "auto") -> bool:
    """Whether fixed policies, and learning runs nobody watches (no trace), run in the compiled
    loop. ``auto``: in a worker process of a pool (it runs many) and wherever numba is loaded
    already, but not for a few runs in a command's own process, where loading the compiled
    loop (~0.4 s) costs more than it saves (one ``minisim run`` and its judging).
    :data:`ENGINE_VARIABLE` overrides ``engine``."""
    import multiprocessing
    import sys

    problem = variable_error()
    if problem is not None:
        raise ValueError(problem)
    chosen = os.environ.get(ENGINE_VARIABLE) or engine
    if chosen not in ENGINES:
        raise ValueError(f"engine {chosen!r}: expected one of {', '.join(ENGINES)}")
    if chosen != "auto":
        return chosen == "kernel"
    return "numba" in sys.modules or multiprocessing.parent_process() is not None


def kernel_runs(
    scenario: Scenario, seed: int, warmup_ms: int | None
) -> tuple[dict[str, dict[str, Any]], dict[str, int | None]] | None:
    """:func:`minisim.runner.policy_value.robot_runs` in the compiled loop, or None if it
    cannot run this scenario (an agent that is not a fixed policy or the random one,
    :func:`minisim.sim.kernel.unsupported`)."""
    learners = scenario.learning.learners
    agents = ("fixed", "random")
    if scenario.learning.mode != "twins" or any(cfg.kind not in agents for _, cfg in learners):
        return None
    from minisim.sim import kernel

    if kernel.unsupported(scenario) is not None:
        return None
    from minisim.model.policies import resolve

    values, asked = {}, {}
    try:
        for name, cfg in learners:
            if cfg.kind == "random":  # D-22: its choices from its own stream, no states asked
                figures, _ = kernel.fixed_run(scenario, seed, kernel.RANDOM, warmup_ms, name)
                values[name], asked[name] = figures, None
            else:
                policy = resolve(cfg.policy, scenario.model)
                values[name], asked[name] = kernel.fixed_run(scenario, seed, policy, warmup_ms)
    except kernel.HeapOverflow:  # more events at once than the loop holds: SimPy's run
        return None
    return values, asked


#: Fixed policies per evaluation task where the compiled loop runs them: a task's own cost
#: (a worker's round trip, its row) is then shared by several ~1 ms runs.
KERNEL_CHUNK = 8


def chunk_for(scenario: Scenario, chunk: int) -> int:
    """Policies per task for ``scenario``: :data:`KERNEL_CHUNK` where the compiled loop runs
    it (:func:`minisim.sim.kernel.unsupported`), else ``chunk`` (the SimPy path's)."""
    from minisim.sim.kernel import unsupported

    return KERNEL_CHUNK if unsupported(scenario) is None else chunk


def prepare(runs: int) -> None:
    """Load the compiled loop before ``runs`` policy runs are made in this process if there
    are enough of them to pay for it (:data:`KERNEL_PAYS`): ``auto`` then runs them there."""
    if runs >= KERNEL_PAYS and os.environ.get(ENGINE_VARIABLE, "auto") == "auto":
        import minisim.sim.kernel.fixed  # noqa: F401
