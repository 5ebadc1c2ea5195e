"""A learning world in the compiled loop: one robot, its household and its learners, run by
:func:`minisim.sim.kernel.loop.run` slice by slice, with what the SimPy path would hand the
tally handed to the same :class:`~minisim.measure.tally.Tally`.

The loop records every step (its end, state, action, outcome, duration, next state, reward
and each learner's Q(s, a) after its update) and every wellbeing sample; :meth:`advance`
replays them into the tally in the order the SimPy path makes its calls (the samples a step's
sync recorded before the step), so every figure of the run is the tally's own, computed from
the same values in the same order. At the end of each advance the learners' tables are copied
back into the Python learners (:meth:`write_back`), which the run's result, a study's
checkpoints and any reader then read as usual.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from operator import length_hint

import numpy as np

from minisim.events import FAILED, LOST, SUCCESS
from minisim.learners import Boltzmann, Constant, DynaQPlus, InverseCount, QLambda, QLearning
from minisim.measure.tally import Tally
from minisim.model.config import HOUR, Scenario
from minisim.model.spaces import N_ACTIONS, N_STATES
from minisim.sim.kernel import inputs
from minisim.sim.kernel import layout as k
from minisim.sim.kernel.fixed import stopped_short
from minisim.sim.kernel.inputs import household, parameters, state
from minisim.sim.kernel.loop import STACK, run

__all__ = ["LearningWorld"]

#: Steps recorded between two drains into the tally.
STEP_CAP = 4096
#: The longest advance: the simulation's slice (Simulation.advance never asks for more).
MAX_ADVANCE_MS = HOUR
_OUTCOMES = {k.SUCCESS: SUCCESS, k.FAILED: FAILED, k.LOST: LOST}


def _tables(learners: Sequence[tuple[str, object]]) -> tuple[np.ndarray, ...]:
    """The learners' tables as the loop holds them, from the Python learners (fresh ones)."""
    n = len(learners)
    size = N_STATES * N_ACTIONS
    li = np.zeros((n, k.N_LI), np.int64)
    lf = np.zeros((n, k.N_LF), np.float64)
    lt = np.zeros((n, k.N_LT, size), np.float64)
    lk = np.zeros((n, k.N_LK, size), np.int64)
    lo = np.zeros((n, size, k.N_OUTCOMES), np.int64)
    lc = np.zeros((n, size, k.N_OUTCOMES), np.float64)
    for j, (lid, learner) in enumerate(learners):
        kind = type(learner)
        if kind not in (QLearning, QLambda, DynaQPlus):
            raise ValueError(f"learner {lid!r}: {kind.__name__} is not compiled")
        drawn = length_hint(learner._random._uniforms) + length_hint(learner._random._normals)
        if learner.real_updates or learner.planning_updates or drawn:
            raise ValueError(f"learner {lid!r}: the compiled loop starts from a fresh learner")
        if isinstance(learner, DynaQPlus) and (
            learner.planning_choice != "uniform"
            or learner.model.plan_untried
            or learner.planning_hook is not None
        ):
            raise ValueError(f"learner {lid!r}: only D-17's uniform planning is compiled")
        li[j, k.L_KIND] = {QLearning: k.Q_LEARNING, QLambda: k.Q_LAMBDA}.get(kind, k.DYNA_Q_PLUS)
        step = learner.step_size
        if isinstance(step, InverseCount):
            li[j, k.L_INVERSE] = 1
        elif isinstance(step, Constant):
            lf[j, k.F_ALPHA] = step.alpha
        else:
            raise ValueError(f"learner {lid!r}: step size {step!r} is not compiled")
        x = learner.exploration
        if isinstance(x, Boltzmann):
            li[j, k.L_EXPLORE] = k.BOLTZMANN
            lf[j, k.F_T0], lf[j, k.F_DR], lf[j, k.F_TMIN] = x.t0, x.dr, x.t_min
        else:
            li[j, k.L_EXPLORE] = k.EPSILON_GREEDY
            lf[j, k.F_EPSILON] = x.epsilon
        lf[j, k.F_GAMMA] = learner.gamma
        if isinstance(learner, QLambda):
            lf[j, k.F_DECAY] = learner._decay
        if isinstance(learner, DynaQPlus):
            li[j, k.L_COUNT_PLANNING] = learner.count_planning
            li[j, k.L_PLAN_STEPS] = learner.planning_steps
            li[j, k.L_MIN_SAMPLES] = learner.model.min_samples
            lf[j, k.F_KAPPA] = learner.kappa
        lt[j, k.T_Q] = learner._q
        lt[j, k.T_ROWMAX, :N_STATES] = learner._rowmax
    return li, lf, lt, lk, lo, lc


class LearningWorld:
    """One world's robot and ``learners`` (Python learners, fresh: their tables are loaded,
    and written back after each :meth:`advance`) in the compiled loop, feeding ``tally``;
    ``acting`` is the learner that chooses (D-13). ``scenario`` is the seed's (D-30)."""

    def __init__(
        self,
        scenario: Scenario,
        seed: int,
        learners: Sequence[tuple[str, object]],
        acting: str,
        tally: Tally,
        warmup_ms: int,
    ) -> None:
        names = [lid for lid, _ in learners]
        self.learners = list(learners)
        self.tally = tally
        self.sample_ms = scenario.metrics.sample_ms
        p, q = parameters(scenario, (0,) * N_STATES, warmup_ms)
        p[k.LEARNERS] = len(learners)
        p[k.ACTING] = names.index(acting)
        p[k.STEP_CAP] = STEP_CAP
        rngs = tuple(learner._random.rng for _, learner in learners)
        self._gens, self._bursts, self._spans, self._people = household(
            scenario, seed, p, q, names[0], rngs
        )
        self._p, self._q = p, q
        self._s = state(scenario.model)
        samples = MAX_ADVANCE_MS // self.sample_ms + 2  # one advance's at most
        p[k.SMP_CAP] = samples
        self._f = np.zeros(k.N_FLOATS + samples, np.float64)
        self._heap = np.zeros((inputs.HEAP, 7), np.int64)
        self._ops = np.zeros((STACK, 4), np.int64)
        self._blocks = np.empty((k.N_BLOCKS, k.BLOCK), np.float64)
        n = len(learners)
        self._records = (
            np.zeros((STEP_CAP, k.N_RI), np.int64),
            np.zeros((STEP_CAP, 1 + n), np.float64),
        )
        self._tables = (
            *_tables(learners),
            np.zeros(N_ACTIONS, np.float64),  # Boltzmann's cdf
            np.zeros(N_STATES, np.int64),  # Q(λ)'s fallen rows
            *self._records,
        )
        self._sinks = [tally.learner_sink(lid) for lid in names]
        self._samples_done = 0  # samples replayed into the tally so far
        self._tail: tuple[int, int, Callable[[int, float], None]] | None = None
        self._tail_done = 0
        self.done_ms = 0

    def add_sampler(self, start_ms: int, every_ms: int, record: Callable[[int, float], None]):
        """Also hand ``record`` the wellbeing every ``every_ms`` from ``start_ms`` (before the
        run; one such sampler): what a sampler process started then records."""
        if self._tail is not None or self.done_ms:
            raise RuntimeError("one extra sampler, added before the run")
        s, p = self._s, self._p
        room = MAX_ADVANCE_MS // every_ms + 2
        p[k.TAIL_EVERY], p[k.TAIL_AT], p[k.TAIL_CAP] = every_ms, len(self._f), room
        s[k.NEXT_TAIL] = start_ms
        self._f = np.concatenate([self._f, np.zeros(room)])
        self._tail = (start_ms, every_ms, record)

    def advance(self, until_ms: int) -> None:
        """Run every event before ``until_ms`` (at most :data:`MAX_ADVANCE_MS` on), the
        samples before it recorded (Simulation.advance's slice end); replay into the tally."""
        if until_ms - self.done_ms > MAX_ADVANCE_MS:
            raise ValueError(f"one advance covers at most {MAX_ADVANCE_MS} ms")
        s = self._s
        while True:
            run(
                s,
                self._f,
                self._p,
                self._q,
                self._heap,
                self._ops,
                self._blocks,
                self._gens,
                self._bursts,
                self._spans,
                self._people,
                until_ms,
                self._tables,
            )
            if s[k.OVERFLOW]:  # a full queue: Simulation runs SimPy instead
                raise stopped_short(int(s[k.OVERFLOW]))
            self._drain()
            if not s[k.PAUSED]:
                break
        self.done_ms = until_ms

    def _drain(self) -> None:
        """The recorded steps and samples into the tally, in the SimPy path's order."""
        s = self._s
        steps, samples = int(s[k.N_STEPS]), int(s[k.N_SMP])
        ints, floats = self._records
        ws = self._f[k.F_SMP : k.F_SMP + samples].tolist()
        first, every = self._samples_done, self.sample_ms
        record, sample, sinks = self.tally.step, self.tally.sample, self._sinks
        outcomes = _OUTCOMES
        done = 0
        for (t, st, a, outcome, duration, s2, before), (r, *qs) in zip(
            ints[:steps].tolist(), floats[:steps].tolist(), strict=True
        ):
            while done < before:
                sample((first + done) * every, ws[done])
                done += 1
            record(t, st, a, outcomes[outcome], r, duration, s2)
            for add, q_after in zip(sinks, qs, strict=True):
                add(st, a, q_after)
        while done < samples:
            sample((first + done) * every, ws[done])
            done += 1
        self._samples_done = first + samples
        s[k.N_STEPS] = 0
        s[k.N_SMP] = 0
        if self._tail is not None:
            start, every, keep = self._tail
            at, n, done = int(self._p[k.TAIL_AT]), int(s[k.N_TAIL]), self._tail_done
            for i, w in enumerate(self._f[at : at + n].tolist()):
                keep(start + (done + i) * every, w)
            self._tail_done = done + n
            s[k.N_TAIL] = 0

    def write_back(self) -> None:
        """The loop's tables into the Python learners: Q, the counts, α, t_A, the row maxima,
        the counters, the traces, the model and the random blocks' positions."""
        li, lf, lt, lk, lo, lc = self._tables[:6]
        for j, (_, learner) in enumerate(self.learners):
            learner._q = lt[j, k.T_Q].tolist()
            learner._n = lk[j, k.K_COUNT].tolist()
            learner._alpha = lt[j, k.T_ALPHA].tolist()
            learner._visits = lk[j, k.K_VISITS, :N_STATES].tolist()
            learner._rowmax = lt[j, k.T_ROWMAX, :N_STATES].tolist()
            learner.real_updates = int(li[j, k.L_REAL])
            learner.planning_updates = int(li[j, k.L_PLANNING])
            if isinstance(learner, QLambda):
                live = lk[j, k.K_LIVE, : li[j, k.L_LIVE_N]].tolist()
                learner._traces = dict(zip(live, lt[j, k.T_TRACE, live].tolist(), strict=True))
            if isinstance(learner, DynaQPlus):
                _model_back(learner.model, j, li, lt, lk, lo, lc)
            blocks = learner._random
            for attr, b in (("_uniforms", 0), ("_normals", 1)):
                row = k.LEARNER_BLOCK + 2 * j + b
                pos = int(self._s[k.POS + row])
                setattr(
                    blocks, attr, iter(self._blocks[row, pos:].tolist() if pos < k.BLOCK else ())
                )


def _model_back(model, j, li, lt, lk, lo, lc) -> None:
    """Model's statistics from the loop's tables (learners.model's layout)."""
    model.samples = lk[j, k.K_SAMPLES].tolist()
    model._m2 = lt[j, k.T_M2].tolist()
    model.steps = int(li[j, k.L_MODEL_STEPS])
    means, stds, lasts = lt[j, k.T_MEAN].tolist(), lt[j, k.T_STD].tolist(), lk[j, k.K_LAST]
    for key, n in enumerate(lk[j, k.K_OUTS_N].tolist()):
        if not n:
            continue
        outs, cdf = lo[j, key, :n].tolist(), lc[j, key, :n].tolist()
        model.outcomes[key], model.outcome_cdf[key] = outs, cdf
        record = model.records[key]
        record[2:8] = [
            means[key],
            stds[key],
            outs[0] if n == 1 else outs,
            None if n == 1 else cdf,
            cdf[-1],
            int(lasts[key]),
        ]
    model.plannable = lk[j, k.K_PLAN, : li[j, k.L_PLAN_N]].tolist()
    model.plan = [model.records[key] for key in model.plannable]
    model.plan_version = len(model.plannable)


def warm() -> None:
    """Load the learning loop (one second of a Dyna-Q+ learner in the default household): the
    first learning run after it costs only itself."""
    scenario = Scenario(name="warm", duration_ms=1000)
    metrics = scenario.metrics
    learner = DynaQPlus(
        N_STATES,
        N_ACTIONS,
        gamma=0.8,
        step_size=InverseCount(),
        exploration=Boltzmann(),
        rng=np.random.default_rng(0),
    )
    tally = Tally(["warm"], window_ms=metrics.window_ms, warmup_ms=0, sample_ms=metrics.sample_ms)
    LearningWorld(scenario, 0, [("warm", learner)], "warm", tally, 0).advance(1000)
