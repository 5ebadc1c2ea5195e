"""Many runs on one executor: the engine under ``minisim sweep``, ``reproduce``, ``study`` and
every other command that runs a plan of independent runs.

A plan is a list of *tasks* (:class:`~minisim.runner.backends.Task`: a key, the fields naming
it, and a call that returns its row). Each finished task's row is appended at once to a results
file (:mod:`.results`: JSON lines, flushed and fsynced); resuming skips the keys already there,
so every task is recorded exactly once however often the plan is stopped and resumed.

Executors (:mod:`.backends`): a local process pool, a Dask cluster through
``Client.get_executor()`` (a LocalCluster or a running scheduler), or this process. Tasks carry
everything they need (resolved scenarios, seeds), so workers read no files and every backend
gives the same rows.

A task that raises becomes a row with ``"status": "error"`` (it would raise again: it is not
retried). A task whose worker died (``BrokenProcessPool``, ``KilledWorker``) is retried once; a
broken local pool fails every task in flight with it, so the retries run one at a time in a pool
of their own, where a second death is that task's own doing and is recorded as its error. A
first stop request cancels the queued tasks and lets the running ones finish (their rows are
written); a second abandons them.
"""

from __future__ import annotations

import concurrent.futures as cf
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import attrs

from minisim.runner.backends import Backend, Task
from minisim.runner.results import ResultsFile


def error_fields(exc: BaseException) -> dict[str, Any]:
    """The fields of a row whose task raised: it would raise again, so it is recorded, not
    retried (the last 4,000 characters of the traceback kept for the reader)."""
    import traceback

    return {
        "status": "error",
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(exc))[-4000:],
    }


@attrs.define
class Outcome:
    """How one invocation of a plan went."""

    planned: int
    already: int
    ran: int = 0
    errors: int = 0
    retried: int = 0
    interrupted: bool = False
    abandoned: int = 0


@attrs.frozen
class _Flight:
    task: Task
    attempt: int
    lane: str
    generation: int


def run_all(
    plan: Iterable[Task],
    results: ResultsFile,
    backend: Backend,
    *,
    should_stop: Callable[[], bool] = lambda: False,
    should_abandon: Callable[[], bool] = lambda: False,
    on_row: Callable[[Mapping[str, Any]], None] | None = None,
    poll: float = 0.2,
    keep_open: bool = False,
) -> Outcome:
    """Run every task of ``plan`` whose key is not already in ``results``, appending each row
    as it ends.

    ``should_stop()``: submit nothing more, cancel what is queued, let the running tasks end;
    ``should_abandon()``: stop at once, dropping the tasks in flight (a resume runs them).
    The backend is closed at the end unless ``keep_open`` (a search submits plan after plan).
    """
    plan = list(plan)
    done = {row["run"] for row in results.rows}
    outcome = Outcome(planned=len(plan), already=sum(t.key in done for t in plan))
    todo = deque(t for t in plan if t.key not in done)
    retry: deque[Task] = deque()
    flights: dict[cf.Future, _Flight] = {}
    cancelled: set[cf.Future] = set()

    def launch(task: Task, lane: str, attempt: int) -> None:
        future = backend.submit(lane, task)  # may replace a pool found broken
        flights[future] = _Flight(task, attempt, lane, backend.generation(lane))

    def record(row: dict[str, Any], attempt: int) -> None:
        row["attempts"] = attempt
        results.append(row)
        outcome.ran += 1
        outcome.errors += row["status"] != "ok"
        if on_row is not None:
            on_row(row)

    stopping = False
    try:
        while True:
            if should_abandon():
                outcome.interrupted = True
                outcome.abandoned = len(flights)
                backend.close(abandon=True)
                return outcome
            if not stopping and should_stop():
                stopping = outcome.interrupted = True
                for future in list(flights):
                    if future.cancel():
                        cancelled.add(future)
            if not stopping:
                main = sum(f.lane == "main" for f in flights.values())
                for _ in range(max(0, backend.window() - main)):
                    if not todo:
                        break
                    launch(todo.popleft(), "main", 1)
                in_retry = sum(f.lane == "retry" for f in flights.values())
                while retry and (backend.retry_slots is None or in_retry < backend.retry_slots):
                    launch(retry.popleft(), "retry", 2)
                    in_retry += 1
            if not flights:
                if stopping or not (todo or retry):
                    break
                continue
            finished, _ = cf.wait(flights, timeout=poll, return_when=cf.FIRST_COMPLETED)
            for future in finished:
                flight = flights.pop(future)
                if future in cancelled:
                    continue  # stopped before it ran: a resume runs it
                exc = future.exception() if not future.cancelled() else cf.CancelledError()
                if exc is None:
                    record(future.result(), flight.attempt)
                elif backend.is_death(exc):
                    backend.died(flight.lane, flight.generation)
                    if flight.attempt == 1:
                        outcome.retried += 1
                        retry.append(flight.task)
                    else:
                        record(_lost(flight.task, exc), flight.attempt)
                else:
                    backend.check()
                    record(_lost(flight.task, exc, "could not run it"), flight.attempt)
    except BaseException:
        backend.close(abandon=True)
        raise
    if not keep_open:
        backend.close()
    return outcome


def _lost(task: Task, exc: BaseException, what: str = "its worker died twice") -> dict:
    row = task.identity()
    row.update(status="error", error=f"{what}: {type(exc).__name__}: {exc}", wall_seconds=None)
    return row


class Stopped(Exception):
    """A stop request ended a plan: the rows written are kept (resumable)."""


def rows_runner(
    results: ResultsFile,
    backend: Backend,
    *,
    should_stop: Callable[[], bool],
    should_abandon: Callable[[], bool],
    on_row: Callable[[Mapping[str, Any]], None] | None = None,
) -> Callable[[list[Task]], list[dict[str, Any]]]:
    """``run(tasks) -> rows`` for a search that plans as it goes (an oracle, a study): each
    call runs what ``results`` lacks of ``tasks`` on ``backend`` (kept open) and returns every
    row of those tasks; a stop request raises :class:`Stopped`."""

    def run(plan: list[Task]) -> list[dict[str, Any]]:
        outcome = run_all(
            plan,
            results,
            backend,
            should_stop=should_stop,
            should_abandon=should_abandon,
            keep_open=True,
            on_row=on_row,
        )
        if outcome.interrupted:
            raise Stopped()
        keys = {t.key for t in plan}
        return [r for r in results.rows if r["run"] in keys]

    return run
