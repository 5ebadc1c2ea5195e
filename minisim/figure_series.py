"""The series the reproduction figures need from one run (Fig. 6, Fig. 8, temperature, actions).

A worker process runs the simulation and sends back its summary and these series, so the parent
draws every figure without re-simulating. They are kept small (binned, truncated) because every
seed of every reading crosses a process boundary:

- ``q_star[lid][s]``: Q(s, a*) after each of the first :data:`Q_STAR_EXECUTIONS` real executions
  of (s, a*), a* the paper's action (D-14's series; Fig. 6);
- ``wellbeing_head``: the regular wellbeing samples of the first :data:`HEAD_MS` (Fig. 8a);
- ``wellbeing_tail``: wellbeing every :data:`TAIL_SAMPLE_MS` over the last :data:`TAIL_MS`
  (Fig. 8b), from an extra sampler process (it only reads the drives: results are unchanged);
- ``temperature[lid]``: per :data:`BIN_MS`, the mean temperature the real steps were chosen at;
- ``actions``: per :data:`BIN_MS`, how often each behaviour was executed.
"""

from __future__ import annotations

from typing import Any

import attrs
import simpy

from minisim.config import HOUR, MINUTE, SECOND
from minisim.metrics import binned_counts, binned_means, reference_series, visit_temperatures
from minisim.results import RunResult
from minisim.robot import Robot
from minisim.simulation import Simulation
from minisim.spaces import N_ACTIONS, PAPER_POLICY

Q_STAR_EXECUTIONS = 400
HEAD_MS = 300 * MINUTE
TAIL_MS = 5 * MINUTE
TAIL_SAMPLE_MS = SECOND
BIN_MS = HOUR


@attrs.frozen
class RunOutput:
    """What a reproduce worker returns: the run's summary dict and its figure series."""

    summary: dict[str, Any]
    series: dict[str, Any]


def _after(env: simpy.Environment, delay_ms: int, process):
    yield env.timeout(delay_ms)
    yield from process


def add_tail_samplers(sim: Simulation) -> dict[str, tuple[list[int], list[float]]]:
    """Sample every robot's wellbeing finely over the run's last :data:`TAIL_MS` (before running);
    returns the (times, values) lists the samplers fill, per robot."""
    start = max(0, sim.scenario.duration_ms - TAIL_MS)
    tails: dict[str, tuple[list[int], list[float]]] = {}

    def sampler(name: str, env: simpy.Environment, robot: Robot):
        tails[name] = ([], [])
        return _after(env, start, robot.sampler(TAIL_SAMPLE_MS, *tails[name]))

    sim.add_process(sampler)
    return tails


def learner_series(series: dict[str, Any], key: str) -> dict[str, Any]:
    """``key`` (``"q_star"``, ``"temperature"``) per learner, whichever robot it lives in: one
    robot holds every learner in shared mode, each has its own in twins mode."""
    out: dict[str, Any] = {}
    for robot in series["robots"].values():
        out.update(robot[key])
    return out


def _seconds(t_ms: list[int]) -> list[float]:
    return [t / 1000 for t in t_ms]


def extract(result: RunResult, tails: dict[str, tuple[list[int], list[float]]]) -> dict[str, Any]:
    """The figure series of a finished run (see the module docstring)."""
    robots: dict[str, Any] = {}
    for name, robot in result.robots.items():
        tr = robot.trajectory
        head = [i for i, t in enumerate(tr.sample_t_ms) if t < HEAD_MS]
        tail_t, tail_w = tails.get(name, ([], []))
        robots[name] = {
            "q_star": {
                lid: [
                    series[:Q_STAR_EXECUTIONS]
                    for series in reference_series(
                        tr.state, tr.action, tr.q_after[lid], PAPER_POLICY
                    )
                ]
                for lid in robot.learners
            },
            "temperature": {
                lid: binned_means(
                    tr.t_ms,
                    visit_temperatures(tr.state, robot.learners[lid].exploration.temperature),
                    BIN_MS,
                    result.sim_ms,
                )
                for lid in robot.learners
            },
            "actions": binned_counts(tr.t_ms, tr.action, N_ACTIONS, BIN_MS, result.sim_ms),
            "wellbeing_head": {
                "t_s": _seconds([tr.sample_t_ms[i] for i in head]),
                "w": [tr.sample_wellbeing[i] for i in head],
            },
            "wellbeing_tail": {"t_s": _seconds(tail_t), "w": list(tail_w)},
        }
    return {"sim_seconds": result.sim_ms / 1000, "bin_seconds": BIN_MS / 1000, "robots": robots}
