"""One run, from a :class:`RunSpec` to a :class:`RunOutput`: the only place that wires a
scenario, a trace writer and a :class:`~minisim.sim.simulation.Simulation` together.

``minisim run``, the sweep and reproduce workers, the Gymnasium environment and every later
many-run command go through :func:`execute` (or :class:`Run`, when the caller advances the
simulation itself), so they share one set of rules:

- outputs are checked before anything is built (:mod:`minisim.runner.outputs`), and claimed
  for the run's whole life: a second run on the same trace or summary is refused at its start;
- the trace writer's life is the run's: finished and renamed when the run ends, also after a
  stop request; kept as a readable ``.part`` when the run raises;
- the summary is written atomically, beside its trace only (``X.mcap.summary.json``), and
  records the overrides and the trace it describes;
- the effective mode is resolved once, here.
"""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import attrs

from minisim import events as ev
from minisim.measure.value import value_figures
from minisim.model.config import Scenario
from minisim.runner import outputs


@attrs.frozen
class RunSpec:
    """What to run and what to keep.

    ``scenario`` is resolved (its ``overrides`` already applied: they are kept for the record);
    ``mode`` None means the scenario's own. ``trace``: write the MCAP trace there (its summary
    goes beside it); ``summary``: write the summary there (for a run without a trace; with a
    trace it defaults to ``TRACE.summary.json``); ``series``: collect the figure series of
    :mod:`minisim.runner.figure_series`. ``force``: replace outputs minisim did not write.
    ``summarize``: False for a run whose summary means nothing (an outside agent's episode):
    no summary is built or written. ``warmup_ms``: where the value (:mod:`minisim.measure.value`)
    starts; None means the scenario's ``[metrics] warmup``. ``oracle``: the oracle's policy
    for the scenario, to report each learner's regret (:func:`minisim.runner.policy_value.judge`).
    ``judge``: False to skip judging the greedy policies on held-out households (a calibration's
    many runs need only the claims, and judging costs more than the run).
    ``keep_steps``: keep every step of the run in memory (the Gymnasium env's ``trajectory``);
    without it memory does not grow with the run's length.
    ``hourly``: False to leave the per-hour series out of the summary (``hourly``: None; for
    ``minisim plot``), a tenth of the run's time: a sweep's untraced runs.
    """

    scenario: Scenario
    seed: int
    mode: str | None = None
    overrides: Mapping[str, object] = attrs.field(factory=dict)
    trace: Path | None = None
    summary: Path | None = None
    series: bool = False
    force: bool = False
    summarize: bool = True
    warmup_ms: int | None = None
    oracle: tuple[int, ...] | None = None
    oracle_source: Mapping[str, Any] | None = None
    judge: bool = True
    keep_steps: bool = False
    hourly: bool = True

    @property
    def effective_mode(self) -> str:
        return self.mode or self.scenario.learning.mode

    @property
    def summary_path(self) -> Path | None:
        if not self.summarize:
            return None
        if self.summary is not None:
            return self.summary
        if self.trace is not None:
            return outputs.summary_path(self.trace, traced=True)
        return None


@attrs.frozen
class RunOutput:
    """What a run produced: its summary dict, the figure series (if asked), where its trace and
    summary were written, and how many messages the trace holds."""

    summary: dict[str, Any]
    series: dict[str, Any] | None = None
    trace: Path | None = None
    summary_path: Path | None = None
    messages: int = 0
    values: dict[str, dict[str, Any]] = attrs.field(factory=dict)


def execute_row(
    row: dict[str, Any], spec: RunSpec, keep: Callable[[RunOutput], Mapping[str, Any]]
) -> dict[str, Any]:
    """A task's row for one run: ``status="ok"`` and what ``keep`` takes from the output, or
    the error's fields (an exception would only raise again: it is recorded, not retried)."""
    try:
        output = execute(spec)
    except Exception as exc:
        from minisim.runner.executor import error_fields

        row.update(error_fields(exc))
        return row
    row.update(status="ok", error=None, **keep(output))
    return row


def input_files(scenario: Scenario) -> list[Path]:
    """Every file a run reads: the scenario, the files it extends, its fixed policies' files,
    the people's calendars. None of them may ever be an output, ``--force`` or not."""
    files = [scenario.source_path, *(path for path, _ in scenario.extends_sources)]
    files += [cfg.policy_source for _, cfg in scenario.learning.learners]
    files += [p.calendar.path for p in scenario.people if p.calendar is not None]
    return [Path(f) for f in files if f]


def check(spec: RunSpec) -> None:
    """Raise :class:`~minisim.runner.outputs.OutputError` if the run's outputs may not be
    written; writes nothing."""
    inputs = input_files(spec.scenario)
    if spec.oracle_source and spec.oracle_source.get("path"):  # --oracle: read, never written
        inputs.append(Path(spec.oracle_source["path"]))
    if spec.trace is not None:
        outputs.check_trace(spec.trace, inputs=inputs, force=spec.force)
    path = spec.summary_path
    if path is not None:
        outputs.check_output(path, outputs.SUMMARY, inputs=inputs, force=spec.force)


class Run:
    """A run in progress: its simulation and its outputs, owned together.

    ``external=True``: the decisions come from outside SimPy (:mod:`minisim.faces.gym`), which
    advances ``simulation.worlds["robot"].external`` and then calls :meth:`finish`.
    Use as a context manager: leaving it on an exception closes the trace as ``.part``.
    """

    def __init__(
        self,
        spec: RunSpec,
        *,
        subscribers: Iterable[Callable[[ev.Record], None]] = (),
        external: bool = False,
    ) -> None:
        from minisim.sim.simulation import Simulation

        check(spec)
        self.spec = spec
        self.writer = None
        subs = list(subscribers)
        mode = "shared" if external else spec.effective_mode
        # One writer per output: held until the summary is written (the trace's writing
        # process, forked, holds it too until its .part is finished).
        self._claim = outputs.claim([spec.trace, spec.summary_path])
        self._done = False
        try:
            check(spec)  # again, claimed: a run killed meanwhile may have left its .part
            if spec.trace is not None:
                from minisim.model.config import for_seed
                from minisim.trace.writer import TraceWriter

                # the trace's clock is the start this seed's household lives (D-30)
                lived = for_seed(spec.scenario, spec.seed)
                self.writer = TraceWriter(spec.trace, lived, seed=spec.seed, mode=mode)
                subs.append(self.writer)
        except BaseException:
            self._claim.release()
            raise
        try:
            self.simulation = Simulation(
                spec.scenario,
                spec.seed,
                mode=mode,
                subscribers=subs,
                external=external,
                warmup_ms=spec.warmup_ms,
                keep_steps=spec.keep_steps,
                hourly=spec.hourly,
                engine=_engine(subs, external),
            )
            self._tails = None
            if spec.series:
                from minisim.runner import figure_series

                self._tails = figure_series.collect(self.simulation)
        except BaseException:
            self.abort()
            raise

    def advance(
        self,
        progress: Callable[[int, int], None] | None = None,
        should_stop: Callable[[], bool] | None = None,
    ) -> None:
        """Run the simulation to its end, or to the slice at which ``should_stop()`` is true."""
        self.simulation.run(progress=progress, should_stop=should_stop)

    def finish(
        self, interrupted: bool | None = None, should_stop: Callable[[], bool] | None = None
    ) -> RunOutput:
        """Close the run: end an external run (``interrupted``: stopped before its end), finish
        the trace, summarize, write the summary. Returns the :class:`RunOutput`.

        ``should_stop`` is asked while the greedy policies are judged (the held-out households
        are runs of their own, up to a minute of them): a stop request there leaves the
        judging's figures out and marks the summary ``"interrupted": true``."""
        try:
            return self._finish(interrupted, should_stop)
        finally:
            self._claim.release()

    def _finish(
        self, interrupted: bool | None, should_stop: Callable[[], bool] | None
    ) -> RunOutput:
        sim = self.simulation
        if sim.external:
            sim.end(bool(interrupted))
        self._done = True
        trace, messages = None, 0
        if self.writer is not None:
            # The writing process finishes the file while the run is summarized and judged: a
            # traced run waits for it anyway (docs/trace-speed.md, the eighth round).
            self.writer.end()
        try:
            summary, values, result = self._summarize(should_stop)
        finally:
            if self.writer is not None:  # closed, and renamed, also if summarizing failed
                trace, messages = self.writer.close(success=True), self.writer.messages
        if self.spec.summarize:
            summary["trace"] = None if trace is None else trace.name
        series = None
        if self._tails is not None:
            from minisim.runner import figure_series

            series = figure_series.extract(result, self._tails)
        for robot in result.robots.values():
            robot.tally.close()  # its series' temporary files: everything is read
        path = self.spec.summary_path
        if path is not None:
            outputs.write_json(path, summary)
        return RunOutput(summary, series, trace, path, messages, values)

    def _summarize(
        self, should_stop: Callable[[], bool] | None
    ) -> tuple[dict[str, Any], dict[str, Any], Any]:
        """The summary (without its ``trace``), the value figures and the result."""
        from minisim.runner.summary import summarize

        sim = self.simulation
        result = sim.result()
        warmup = self.spec.warmup_ms
        if warmup is None:
            warmup = self.spec.scenario.metrics.warmup_ms
        values = {
            name: value_figures(robot.tally, warmup, result.sim_ms)
            for name, robot in result.robots.items()
        }
        summary: dict[str, Any] = {}
        if self.spec.summarize:
            summary = summarize(result)
            _add_values(summary, values, warmup)
            if self.spec.judge and not _add_judgement(
                summary, result, self.spec.oracle, should_stop
            ):
                summary["interrupted"] = True
            if self.spec.oracle is not None:
                # Which oracle the regret is against: a reader can trace every number back.
                summary["oracle"] = dict(self.spec.oracle_source or {})
            summary["overrides"] = {k: _plain(v) for k, v in self.spec.overrides.items()}
        return summary, values, result

    def abort(self) -> None:
        """The run failed: keep what the trace holds as a readable ``.part``."""
        self._done = True
        try:
            if self.writer is not None:
                with contextlib.suppress(Exception):
                    self.writer.close(success=False)
        finally:
            self._claim.release()

    def __enter__(self) -> Run:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None and not self._done:
            self.abort()
        self._claim.release()


def _engine(subscribers: Sequence[object], external: bool) -> str:
    """The engine of a run: the compiled loop where nothing watches the run as it goes (no
    trace, no outside agent) and :func:`~minisim.runner.engine.use_kernel` says it pays (a
    pool's worker; numba loaded already), else SimPy. Both give the same run to the bit."""
    if subscribers or external:
        return "simpy"
    from minisim.runner.engine import use_kernel

    return "kernel" if use_kernel() else "simpy"


def _add_values(summary: dict[str, Any], values: Mapping[str, dict], warmup_ms: int) -> None:
    """The value after the warm-up (:mod:`minisim.measure.value`): the run's in shared mode, each
    learner's own robot's in twins mode."""
    if summary["mode"] == "twins":
        for lid, entry in summary["learners"].items():
            entry["value"] = values[lid]
    else:
        summary["value"] = values["robot"]
    summary["warmup_seconds"] = warmup_ms / 1000


def _add_judgement(
    summary: dict[str, Any],
    result: Any,
    oracle: Any,
    should_stop: Callable[[], bool] | None = None,
) -> bool:
    """Each learner's greedy policy judged on held-out households (and its regret); False
    when a stop request ended the judging (nothing added)."""
    from minisim.measure.metrics import tied_states
    from minisim.runner.policy_value import judge

    learners = {lid: lr for robot in result.robots.values() for lid, lr in robot.learners.items()}
    greedy = {lid: lr.policy for lid, lr in learners.items()}
    tied = {lid: tied_states(lr.q) for lid, lr in learners.items()}
    judged = judge(result.scenario, result.seed, greedy, oracle, tied, should_stop)
    if judged is None:
        return False
    for lid, figures in judged.items():
        summary["learners"][lid].update(figures)
    return True


def _plain(value: object) -> object:
    """An override value as JSON can hold it (tuples and attrs records from the loader)."""
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return str(value)


def execute(
    spec: RunSpec,
    *,
    subscribers: Iterable[Callable[[ev.Record], None]] = (),
    progress: Callable[[int, int], None] | None = None,
    should_stop: Callable[[], bool] | None = None,
) -> RunOutput:
    """Run ``spec`` to its end (or to a stop request, then ``"interrupted": true``)."""
    with Run(spec, subscribers=subscribers) as run:
        run.advance(progress, should_stop)
        return run.finish(should_stop=should_stop)
