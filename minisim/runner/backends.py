"""Where a plan's tasks run: a local process pool (:class:`ProcessBackend`), a Dask cluster
(:class:`DaskBackend`) or this process (:class:`InlineBackend`, for tests and small plans).
Tasks carry everything they need (resolved scenarios, seeds), so every backend gives the same
rows."""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import multiprocessing as mp
import os
import signal
import threading
import time
from concurrent.futures.process import BrokenProcessPool
from multiprocessing import forkserver
from typing import Any, Protocol


class BackendLost(Exception):
    """The executor is gone (e.g. the Dask scheduler): the plan stops, resumable."""


class Task(Protocol):
    """One unit of a plan, sent to a worker (picklable; no file access needed to run it)."""

    key: str

    def identity(self) -> dict[str, Any]:
        """The fields naming the task, first in its row (``"run"`` is the key)."""

    def __call__(self) -> dict[str, Any]:
        """Run it; return its row (an exception of the run belongs in the row, not raised)."""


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


@contextlib.contextmanager
def _no_working_directory_on_path():
    """Start the fork server without the working directory on its ``sys.path``.

    The server is started as ``python -c ...``, which puts the working directory first on its
    path, and it imports minisim there (the preload) before it sets the parent's path. Run from
    the folder that holds a clone of minisim (a folder named ``minisim``, with ``studies/``
    in it), that folder was imported instead, as a namespace package, and every task failed to
    unpickle in the workers forked from it. ``PYTHONSAFEPATH`` (Python 3.11) leaves it out."""
    before = os.environ.get("PYTHONSAFEPATH")
    os.environ["PYTHONSAFEPATH"] = "1"
    try:
        yield
    finally:
        if before is None:
            del os.environ["PYTHONSAFEPATH"]
        else:
            os.environ["PYTHONSAFEPATH"] = before


@contextlib.contextmanager
def _sigint_blocked():
    """The processes started meanwhile (the fork server) ignore SIGINT from their first
    instruction: an ignored signal stays ignored through exec, and Python keeps it so. Else a
    Ctrl-C to the process group while the server's interpreter starts, before any of
    minisim's code runs, kills it with a traceback. This process holds its own SIGINT back
    meanwhile (blocked, so not lost) and takes it when the block ends: its handler asks the
    run to stop."""
    if not hasattr(signal, "pthread_sigmask"):  # pragma: no cover - not POSIX
        yield
        return
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT})
    try:
        handler = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: signals are the main thread's business
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)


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
            # minisim and the compiled loop, loaded once for every worker, deaf to Ctrl-C.
            self._ctx.set_forkserver_preload(["minisim.runner.worker_preload"])
            with _no_working_directory_on_path(), _sigint_blocked():
                forkserver.ensure_running()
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
        except (BrokenProcessPool, EOFError, ConnectionError):
            # Broke before its futures told us, or the fork server died (a signal to the
            # process group while it started): a new pool (and server) for the next task.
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
                silence_logs=50,  # CRITICAL: a worker losing the scheduler at a stop is none
                preload=["minisim.runner.dask_preload"],  # a Ctrl-C is the command's to take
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


class InlineBackend:
    """Runs each task in this process as it is submitted: no workers to start, the same rows
    (tests, debugging, plans too small to be worth a pool)."""

    retry_slots = 1

    def window(self) -> int:
        return 1

    def submit(self, lane: str, task: Task) -> cf.Future:
        future: cf.Future = cf.Future()
        try:
            future.set_result(_call(task))
        except Exception as exc:  # a task returns its own errors: this one could not run
            future.set_exception(exc)
        return future

    def generation(self, lane: str) -> int:
        return 0

    def is_death(self, exc: BaseException) -> bool:
        return False

    def died(self, lane: str, generation: int) -> None:
        pass

    def check(self) -> None:
        pass

    def close(self, abandon: bool = False) -> None:
        pass
