"""The series the reproduction figures need from one run (Fig. 6, Fig. 8, temperature, actions).

A worker process runs the simulation and sends back its summary and these series, so the parent
draws every figure without re-simulating. They are kept small (binned, truncated) because every
seed of every reading crosses a process boundary, and they are collected as the run goes
(:class:`~minisim.measure.tally.FigureSeries`, opted into by :func:`collect`), so a run that
collects
them keeps no per-step record either:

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

from minisim.model.config import HOUR, MINUTE, SECOND
from minisim.model.spaces import PAPER_POLICY
from minisim.sim.results import RunResult
from minisim.sim.simulation import Simulation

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


def add_tail_samplers(sim: Simulation) -> dict[str, tuple[list[int], list[float]]]:
    """Sample every robot's wellbeing finely over the run's last :data:`TAIL_MS` (before running);
    returns the (times, values) lists the samplers fill, per robot."""
    start = max(0, sim.scenario.duration_ms - TAIL_MS)
    tails: dict[str, tuple[list[int], list[float]]] = {}

    def recorder(name: str):
        times, values = tails[name] = ([], [])

        def record(t_ms: int, w: float) -> None:
            times.append(t_ms)
            values.append(w)

        return record

    sim.add_sampler(start, TAIL_SAMPLE_MS, recorder)
    return tails


def collect(sim: Simulation) -> dict[str, tuple[list[int], list[float]]]:
    """Collect the figure series of ``sim`` (before running it): the tail samplers
    (:func:`add_tail_samplers`, whose lists it returns) and every robot's per-step figures."""
    for world in sim.worlds.values():
        explorations = {lid: learner.exploration for lid, learner in world.learners}
        world.tally.collect_figures(explorations, BIN_MS, HEAD_MS)
    return add_tail_samplers(sim)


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
    """The figure series of a finished run whose figures were collected (see :func:`collect`)."""
    robots: dict[str, Any] = {}
    for name, robot in result.robots.items():
        tally = robot.tally
        figures = tally.figures
        if figures is None:
            raise ValueError("the run did not collect its figure series (figure_series.collect)")
        if tally.reference != PAPER_POLICY:
            raise ValueError("the figure series are D-14's series against the paper's policy")
        actions, temperatures = figures.binned(result.sim_ms)
        tail_t, tail_w = tails.get(name, ([], []))
        robots[name] = {
            "q_star": {
                lid: [list(series[:Q_STAR_EXECUTIONS]) for series in tally.d14[lid]]
                for lid in robot.learners
            },
            "temperature": {lid: temperatures[lid] for lid in robot.learners},
            "actions": actions,
            "wellbeing_head": {
                "t_s": _seconds(figures.head_t_ms),
                "w": list(figures.head_w),
            },
            "wellbeing_tail": {"t_s": _seconds(tail_t), "w": list(tail_w)},
        }
    return {"sim_seconds": result.sim_ms / 1000, "bin_seconds": BIN_MS / 1000, "robots": robots}
