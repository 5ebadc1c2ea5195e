"""The trace's writing process: reads the run's batches of records (a thread reading ahead),
hands them to the writer's core (:class:`.core._Core`) and tells the parent how it ended.

A module of its own: what runs in the child (signals, garbage collection, the reader thread,
errors sent back over the pipe) is apart from the run's side of the writer (:mod:`.writer`).
"""

from __future__ import annotations

import contextlib
import gc
import queue
import signal
import threading
from collections.abc import Callable
from multiprocessing.connection import Connection
from pathlib import Path

import msgspec

from minisim import events as ev
from minisim.model.config import Scenario
from minisim.trace.core import _Core


def _writer_main(
    conn: Connection,
    inherited: Connection | None,
    path: Path,
    scenario: Scenario,
    seed: int,
    mode: str,
) -> None:
    """The writing process: rebuilds the parent's records and writes the trace.

    It ignores SIGINT/SIGTERM (the parent decides when the run ends) and, if the parent dies
    (the pipe closes), finishes the file it has, left as ``.part`` for ``minisim recover``.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    if inherited is not None:
        # A forked child holds a copy of the parent's end of the pipe: closed, so that the
        # parent's death reaches recv_bytes() as EOF instead of leaving this process waiting.
        inherited.close()
        # The parent's objects, inherited, are never garbage here: out of the collector's way
        # (its passes would walk them all, and touching them copies their pages).
        gc.freeze()
    # Each message makes short-lived dicts and tuples, freed by reference counting; none of
    # them form cycles, so the collector's passes (every 700 allocations) find nothing: rare
    # ones instead (3% of the process's instructions, measured with callgrind).
    gc.set_threshold(50_000, 50, 100)
    try:
        core = _Core(path, scenario, seed=seed, mode=mode)
    except OSError as exc:
        _report(conn, exc)
        return
    decode = msgspec.msgpack.Decoder(list[ev.Record]).decode
    handlers = core.handlers
    finished = False
    batches = _read_ahead(conn)
    try:
        while data := batches():
            for record in decode(data):
                handlers[type(record)](record)
        finished = True
    except EOFError:
        pass
    except OSError as exc:  # a full disk, an I/O error: the parent says it, in one line
        with contextlib.suppress(OSError):
            core.finish()  # what can still be written stays in the .part
        _report(conn, exc)
        return
    try:
        core.finish()
    except OSError as exc:
        _report(conn, exc)
        return
    if finished:
        conn.send(core.messages)


#: Batches the writing process reads ahead of the one it is writing (each a slice of the run,
#: at most an hour: ~100 kB). What it has read but not written is lost if the machine crashes.
_READ_AHEAD = 4


def _read_ahead(conn: Connection) -> Callable[[], bytes]:
    """The batches from ``conn`` (``b""`` ends them; ``EOFError``/``OSError`` as read), read by
    a thread up to :data:`_READ_AHEAD` ahead. Both processes' work per batch varies: reading
    one at a time, each waited for the other now and then, and a traced run took 58 ms longer
    than its busier process's CPU time (median of 20 five-day runs); reading 16 ahead, 32 ms
    (4 and 16 did not differ: 47 and 41 ms over 15 runs each, later). Reading blocks outside
    the GIL, so the thread takes little from the writing."""
    ready: queue.Queue[bytes | BaseException] = queue.Queue(maxsize=_READ_AHEAD)

    def read() -> None:
        while True:
            try:
                data = conn.recv_bytes()
            except (EOFError, OSError) as exc:
                ready.put(exc)
                return
            ready.put(data)
            if not data:
                return

    threading.Thread(target=read, name="minisim-trace-reader", daemon=True).start()

    def get() -> bytes:
        item = ready.get()
        if isinstance(item, BaseException):
            raise item
        return item

    return get


def _report(conn: Connection, exc: OSError) -> None:
    """Tell the parent why the trace cannot be written (it raises it from ``close()``)."""
    cause = exc
    while cause.__cause__ is not None and isinstance(cause.__cause__, OSError):
        cause = cause.__cause__
    text = cause.strerror or str(cause)
    with contextlib.suppress(OSError, EOFError):
        name = getattr(cause, "filename", None)
        conn.send(("error", f"{name}: {text}" if name else text))
