"""Many runs on one executor: the engine under ``minisim sweep``, ``reproduce`` and every other
command that runs a plan of independent runs.

A plan is a list of *tasks* (:class:`Task`: a key, the fields naming it, and a call that returns
its row). Each finished task's row is appended at once to a results file (JSON lines, flushed and
fsynced); resuming skips the keys already there, so every task is recorded exactly once however
often the plan is stopped and resumed.

Executors: a local :class:`~concurrent.futures.ProcessPoolExecutor` (:class:`ProcessBackend`) or
a Dask cluster through ``Client.get_executor()`` (:class:`DaskBackend`, a LocalCluster or a
running scheduler). Tasks carry everything they need (resolved scenarios, seeds), so workers
read no files and every backend gives the same rows.

A task that raises becomes a row with ``"status": "error"`` (it would raise again: it is not
retried). A task whose worker died (``BrokenProcessPool``, ``KilledWorker``) is retried once; a
broken local pool fails every task in flight with it, so the retries run one at a time in a pool
of their own, where a second death is that task's own doing and is recorded as its error. A
first stop request cancels the queued tasks and lets the running ones finish (their rows are
written); a second abandons them.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import json
import multiprocessing as mp
import os
import signal
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Mapping
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any, Protocol

import attrs

try:  # POSIX: one command at a time writes a results file
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]


#: Row fields that name a run, quoted when a results file holds runs a plan does not plan.
_NAMING = ("cell", "overrides", "seed_index", "seed", "reading")


class ResultsError(Exception):
    """A results file that cannot be written or continued (a usage error: exit status 2)."""


class BackendLost(Exception):
    """The executor is gone (e.g. the Dask scheduler): the plan stops, resumable."""


class Task(Protocol):
    """One unit of a plan, sent to a worker (picklable; no file access needed to run it)."""

    key: str

    def identity(self) -> dict[str, Any]:
        """The fields naming the task, first in its row (``"run"`` is the key)."""

    def __call__(self) -> dict[str, Any]:
        """Run it; return its row (an exception of the run belongs in the row, not raised)."""


def error_fields(exc: BaseException) -> dict[str, Any]:
    """The fields of a row whose task raised: it would raise again, so it is recorded, not
    retried (the last 4,000 characters of the traceback kept for the reader)."""
    import traceback

    return {
        "status": "error",
        "error": f"{type(exc).__name__}: {exc}",
        "traceback": "".join(traceback.format_exception(exc))[-4000:],
    }


def _call(task: Task) -> dict[str, Any]:
    return task()


def _worker_init(owner: int | None = None) -> None:
    # Ctrl-C in a terminal reaches the whole process group: the parent decides what stops.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    if owner is not None:
        _die_with(owner)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # alive, another user's (the pid was reused)
        return False
    return True


def _die_with(owner: int) -> None:
    """A worker ends when the command that owns the pool ends, even by SIGKILL: no orphaned
    pools of 200 MB processes asleep forever. Its parent is the fork server, not the command,
    so the kernel's parent-death signal cannot tell; a thread checks the owner every second."""
    if not _alive(owner):
        os._exit(1)

    def watch() -> None:
        while _alive(owner):
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="minisim-owner-watch", daemon=True).start()


# --------------------------------------------------------------------------------------------
# The results file


def read_rows(path: Path) -> tuple[list[dict[str, Any]], int]:
    """The rows of a results file and the byte length of its complete lines (a crash can leave
    a last line half written: it is not a row, and resuming cuts it off)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    rows = []
    for number, line in enumerate(data[:end].splitlines(), 1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except ValueError:
            row = None
        if not isinstance(row, dict) or not isinstance(row.get("run"), str):
            raise ResultsError(
                f"{path}:{number}: not a row of a minisim results file (a JSON object with "
                "'run'): choose another --out"
            )
        rows.append(row)
    return rows, end


class ResultsFile:
    """``results.jsonl``, open for appending: one JSON object per line, on disk once written."""

    def __init__(self, path: Path, handle: Any, rows: list[dict[str, Any]], dropped: int) -> None:
        self.path, self._handle = path, handle
        #: Rows already there (resume), in file order, and how many bytes of a torn line were cut.
        self.rows, self.dropped = rows, dropped

    @staticmethod
    def check(path: Path, planned: Iterable[str] | None, *, resume: bool) -> tuple[list[dict], int]:
        """The rows to keep (see :func:`read_rows`), or :class:`ResultsError` if ``path`` holds
        results and ``resume`` is not set, or holds runs this plan does not plan (``planned``
        None: a search whose plan grows as it goes, any row is kept). Writes nothing.
        """
        if path.exists() and path.stat().st_size > 0 and not resume:
            raise ResultsError(
                f"{path} already holds results: pass --resume to continue it, or choose "
                "another --out"
            )
        rows, end = read_rows(path) if resume and path.exists() else ([], 0)
        seen: set[str] = set()
        for row in rows:
            if row["run"] in seen:
                raise ResultsError(
                    f"{path}: the run {row['run']} is there twice; a results file holds every "
                    "run once (was it edited, or two files joined?): choose another --out"
                )
            seen.add(row["run"])
        if planned is None:
            return rows, end
        planned = set(planned)
        unknown = [r for r in rows if r["run"] not in planned]
        if unknown:
            first = {k: v for k, v in unknown[0].items() if k in _NAMING}
            raise ResultsError(
                f"{path} holds {len(unknown)} runs that this command does not plan (first: "
                f"{json.dumps(first, default=str)}): the scenario, an override, a reading, the "
                "number of seeds or the sweep file changed since; choose another --out"
            )
        return rows, end

    @classmethod
    def open(cls, path: Path, planned: Iterable[str] | None, *, resume: bool) -> ResultsFile:
        """Create ``path`` or, with ``resume``, continue it (after :meth:`check`); a torn last
        line is cut off. Only one sweep at a time may hold a results file."""
        rows, end = cls.check(path, planned, resume=resume)
        path.parent.mkdir(parents=True, exist_ok=True)
        handle = open(path, "ab")  # noqa: SIM115 - held open for the whole sweep
        if fcntl is not None:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.close()
                raise ResultsError(f"{path} is being written by another sweep") from None
        size = handle.seek(0, os.SEEK_END)
        if size > end:
            handle.truncate(end)
        return cls(path, handle, rows, size - end)

    def append(self, row: Mapping[str, Any]) -> None:
        self._handle.write(json.dumps(row, ensure_ascii=False, default=str).encode() + b"\n")
        self._handle.flush()
        os.fsync(self._handle.fileno())
        self.rows.append(dict(row))  # a later plan on the same file skips it

    def close(self) -> None:
        self._handle.close()


# --------------------------------------------------------------------------------------------
# Executors


class Backend(Protocol):
    """What the runner needs of an executor."""

    #: How many runs the retry lane may hold at once (``None``: no limit).
    retry_slots: int | None

    def window(self) -> int:
        """Runs to keep in flight in the main lane (queued ones are cancelled on a stop)."""

    def submit(self, lane: str, task: Task) -> cf.Future: ...

    def generation(self, lane: str) -> int: ...

    def is_death(self, exc: BaseException) -> bool:
        """Whether ``exc`` says the run's worker died (retry once) rather than the run failed."""

    def died(self, lane: str, generation: int) -> None:
        """A run of ``lane`` submitted at ``generation`` lost its worker: repair the lane."""

    def check(self) -> None:
        """Raise :class:`BackendLost` if the executor can no longer run anything."""

    def close(self, abandon: bool = False) -> None: ...


def default_workers() -> int:
    """All the cores this process may use."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        return os.cpu_count() or 1


class ProcessBackend:
    """Local worker processes: ``workers`` for the runs, one more for retries, when needed.

    Workers start from a fork server that has imported minisim (fast, and no threads of the
    parent are forked); elsewhere they are spawned.
    """

    retry_slots = 1

    def __init__(self, workers: int) -> None:
        self.workers = workers
        if "forkserver" in mp.get_all_start_methods():
            self._ctx = mp.get_context("forkserver")
            self._ctx.set_forkserver_preload(
                [
                    "minisim.runner",
                    "minisim.sim.simulation",
                    "minisim.runner.summary",
                    "minisim.studies.sweep.runs",
                ]
            )
        else:  # pragma: no cover - not POSIX
            self._ctx = mp.get_context("spawn")
        self._pools: dict[str, cf.ProcessPoolExecutor | None] = {"main": None, "retry": None}
        self._generation = {"main": 0, "retry": 0}

    def _pool(self, lane: str) -> cf.ProcessPoolExecutor:
        pool = self._pools[lane]
        if pool is None:
            pool = cf.ProcessPoolExecutor(
                self.workers if lane == "main" else 1,
                mp_context=self._ctx,
                initializer=_worker_init,
                initargs=(os.getpid(),),
            )
            self._pools[lane] = pool
        return pool

    def window(self) -> int:
        return 2 * self.workers

    def submit(self, lane: str, task: Task) -> cf.Future:
        try:
            return self._pool(lane).submit(_call, task)
        except BrokenProcessPool:  # broke before its futures told us
            self.died(lane, self._generation[lane])
            return self._pool(lane).submit(_call, task)

    def generation(self, lane: str) -> int:
        return self._generation[lane]

    def is_death(self, exc: BaseException) -> bool:
        # A future cancelled by anyone but the runner did not run: as good as a death.
        return isinstance(exc, BrokenProcessPool | cf.CancelledError)

    def died(self, lane: str, generation: int) -> None:
        if generation != self._generation[lane]:
            return  # that pool is already replaced
        pool = self._pools[lane]
        if pool is not None:
            pool.shutdown(wait=False, cancel_futures=True)
        self._pools[lane] = None
        self._generation[lane] += 1

    def check(self) -> None:
        pass

    def close(self, abandon: bool = False) -> None:
        for lane, pool in self._pools.items():
            if pool is None:
                continue
            processes = list((getattr(pool, "_processes", None) or {}).values())
            pool.shutdown(wait=not abandon, cancel_futures=True)
            if abandon:
                for process in processes:
                    with contextlib.suppress(Exception):
                        process.terminate()
                for process in processes:
                    with contextlib.suppress(Exception):
                        process.join(5)
            self._pools[lane] = None


class DaskBackend:
    """A Dask cluster: a LocalCluster of ``workers`` processes (``address=None``) or the
    scheduler at ``address``. Dask places the tasks; its own retries of a task whose worker died
    (``distributed.scheduler.allowed-failures``) come before the ``KilledWorker`` retried here."""

    retry_slots = None

    def __init__(self, address: str | None = None, workers: int | None = None) -> None:
        from distributed import Client, LocalCluster

        self._cluster = None
        if address is None:
            self._cluster = LocalCluster(
                n_workers=workers or default_workers(),
                threads_per_worker=1,  # a run holds the GIL: one process per core
                processes=True,
                host="127.0.0.1",
                dashboard_address=None,
                silence_logs=40,  # logging.ERROR
            )
            self.client = Client(self._cluster)
        else:
            self.client = Client(address, timeout="30s")
        self.address = self.client.scheduler.address
        self.client.wait_for_workers(1, timeout="120s")
        self._executor = self.client.get_executor(pure=False)
        self._threads = 1
        self._checked = 0.0

    def window(self) -> int:
        now = time.monotonic()
        if now - self._checked > 5:  # workers may join or leave
            self._threads = max(1, sum(self.client.nthreads().values()))
            self._checked = now
        return 2 * self._threads

    def submit(self, lane: str, task: Task) -> cf.Future:
        return self._executor.submit(_call, task)

    def generation(self, lane: str) -> int:
        return 0

    def is_death(self, exc: BaseException) -> bool:
        from distributed import KilledWorker

        return isinstance(exc, KilledWorker | cf.CancelledError)

    def died(self, lane: str, generation: int) -> None:
        pass

    def check(self) -> None:
        if self.client.status != "running":
            raise BackendLost(f"lost the Dask scheduler at {self.address} ({self.client.status})")

    def close(self, abandon: bool = False) -> None:
        with contextlib.suppress(Exception):
            self._executor.shutdown(wait=not abandon)
        with contextlib.suppress(Exception):
            self.client.close()
        if self._cluster is not None:
            with contextlib.suppress(Exception):
                self._cluster.close()


# --------------------------------------------------------------------------------------------
# The loop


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
