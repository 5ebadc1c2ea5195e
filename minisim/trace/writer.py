"""The MCAP trace writer: an event subscriber (docs/model.md's run, as Foxglove sees it).

Writing the trace costs more than the simulation, so it runs in a process of its own
(:class:`TraceWriter`): this module is the run's side, which batches the records, starts the
writing process (:mod:`.writing_process`) and ends it. There the writer's core (:mod:`.core`,
with :mod:`.drive_points` and :mod:`.record_messages`) turns the records into messages.

Crash safety: the file is written as ``<name>.part``, flushed every ``[trace] flush_every`` of
simulated time, finished in :meth:`TraceWriter.close` (the CLI calls it in ``finally`` and after
SIGINT/SIGTERM stop the run), and renamed to ``<name>`` on success.
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import weakref
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from minisim import events as ev
from minisim.model.config import Scenario

# ``name as name``: imported from here before the writer's core had modules of its own.
from minisim.trace.core import CHUNK_SIZE as CHUNK_SIZE
from minisim.trace.core import _Core
from minisim.trace.core import start_ns as start_ns
from minisim.trace.record_messages import qtable_message as qtable_message
from minisim.trace.robot_state import _Robot as _Robot
from minisim.trace.robot_state import _Segment as _Segment
from minisim.trace.writing_process import _READ_AHEAD as _READ_AHEAD
from minisim.trace.writing_process import _read_ahead as _read_ahead
from minisim.trace.writing_process import _writer_main

#: Records forwarded per batch to the writing process (at most: also at every flush time).
_BATCH = 2048


class TraceWriter:
    """Writes every record of a run to ``path`` (via ``path.part``). Use as a subscriber.

    Profiled, writing the trace cost about twice the simulation in Python (the lossless drive
    points, the overview, JSON, MCAP framing): here it runs in a second process. The bus
    appends each record to this subscriber's buffer (its ``sink``); at the end of each slice
    of the run (``slice_ended``, at least every flush period: ``slice_ms``) the batch is
    forwarded, encoded by msgspec (MessagePack, in C: a sixth of what pickling it cost).
    Everything else, the Q tables' messages included, is built in the writing process: on an
    idle machine this process, the run's, is the slower of the two (docs/trace-speed.md). Called
    directly, it takes one record (and forwards a batch that passes a flush time). The process
    decodes the same records and runs the same code (:class:`_Core`) on the same sequence, so
    the bytes do not depend on the batching. A daemon process (a worker of a process pool, of
    Gymnasium's AsyncVectorEnv) may not start children: there the records go to
    :class:`_Core` in this process, to the same bytes.
    """

    #: The lossless drives already give the wellbeing at every tick (:meth:`ev.Bus.wants`).
    ignores = frozenset({ev.Sample})

    def __new__(cls, *args: Any, **kwargs: Any) -> TraceWriter:
        if cls is TraceWriter and mp.current_process().daemon:
            cls = _InProcessTraceWriter
        return super().__new__(cls)

    def __init__(self, path: Path | str, scenario: Scenario, *, seed: int, mode: str) -> None:
        self.path = Path(path)
        self.part = self.path.with_name(self.path.name + ".part")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.messages = 0
        self._closed = False
        self._ended = False
        self._core: _Core | None = None
        self._start(scenario, seed, mode)

    def _start(self, scenario: Scenario, seed: int, mode: str) -> None:
        """Start the writing process."""
        self._flush_every = self.slice_ms = scenario.trace.flush_every_ms
        self._next_send = self._flush_every
        self._buffer: list[ev.Record] = []
        # The bus hands the records straight to the buffer (:class:`ev.Bus`), in C: calling
        # this object for each was a sixth of what the trace added to the simulation's
        # process (callgrind). They go at slice ends, which come at least every flush period.
        self.sink = self._buffer.append
        self._encode = msgspec.msgpack.Encoder(enc_hook=_plain).encode
        methods = mp.get_all_start_methods()
        ctx = mp.get_context("fork" if "fork" in methods else "spawn")
        self._conn, child = ctx.Pipe()
        inherited = self._conn if ctx.get_start_method() == "fork" else None
        self._process = ctx.Process(
            target=_writer_main,
            args=(child, inherited, self.path, scenario, seed, mode),
            name="minisim-trace-writer",
            daemon=True,
        )
        self._process.start()
        child.close()
        # Batches are sent from the run's own thread: when the process is behind, the run waits
        # in write() (the process is then the slower of the two anyway). A sending thread, as
        # before, had to win the GIL back from the busy simulation after every write (up to the
        # 5 ms switch interval each); now and then it fell behind and left the process waiting
        # for data (3 of 7 runs at 2.1-2.5x the untraced run, against at most 2.0x without it).
        self._send_error: BaseException | None = None
        # A writer never closed (the program ends without close()): at exit the pipe closes,
        # so the process sees EOF and ends too, its file left as ``.part`` (it ignores SIGTERM,
        # and multiprocessing's exit handler would otherwise wait for it forever).
        self._abandon = weakref.finalize(self, self._conn.close)

    def __call__(self, record: ev.Record) -> None:
        """Take one record (a caller that is no :class:`ev.Bus`: the bus uses :attr:`sink`)."""
        self._buffer.append(record)
        self.slice_ended(record.t_ms)

    def slice_ended(self, t_ms: int) -> None:
        """The records up to ``t_ms`` are in: forward them once they pass the next flush time
        (or fill a batch)."""
        if t_ms >= self._next_send or len(self._buffer) >= _BATCH:
            self._send(t_ms)

    def _send(self, t_ms: int) -> None:
        """Forward the batch; the next one goes at the latest when the records pass the next
        flush time, so the process can flush what a crash must not lose."""
        batch = self._buffer
        if batch:
            data = self._encode(batch)
            batch.clear()  # the same list: the bus appends to it
            if self._send_error is None:  # after a failed send the records are dropped
                try:
                    self._conn.send_bytes(data)
                except OSError as exc:  # the process is gone: close() says why
                    self._send_error = exc
                except BaseException as exc:
                    # Interrupted mid-batch (a KeyboardInterrupt): what follows could not be
                    # read; the process finishes its file at the end of the stream.
                    self._send_error = exc
                    self._conn.close()
                    raise
        every = self._flush_every
        self._next_send = (t_ms // every + 1) * every

    def end(self) -> None:
        """Hand over the run's last records and the end of them: the writing process finishes
        the file while this one goes on (the run judges its greedy policies meanwhile, on the
        other core); :meth:`close` then waits for it. Nothing to do in this process's own
        writer (:class:`_InProcessTraceWriter`), which writes at :meth:`close`."""
        if self._ended or self._core is not None:  # close() ends it first, then itself
            return
        self._ended = True
        self._send(0)
        if self._send_error is None:
            with contextlib.suppress(OSError):  # gone: the exit code says how
                self._conn.send_bytes(b"")  # the end of the records

    def close(self, success: bool = True) -> Path:
        """Write what is buffered, finish the file and, on success, rename it from ``.part``.

        Returns the path of the file left on disk.
        """
        if self._closed:
            return self.path if success else self.part
        self._closed = True
        if self._core is not None:
            self._core.finish()
            self.messages = self._core.messages
        else:
            self.end()
            reply: object = None
            with contextlib.suppress(OSError, EOFError):  # gone: the exit code says how
                reply = self._conn.recv()
            self._abandon.detach()
            self._conn.close()
            self._process.join()
            if isinstance(reply, tuple) and reply[:1] == ("error",):
                why = str(reply[1]).removeprefix(f"{self.part}: ")  # named once
                raise OSError(f"cannot write the trace {self.part}: {why}")
            if isinstance(reply, int):
                self.messages = reply
            if self._process.exitcode != 0:
                raise OSError(
                    f"the trace writer process failed (exit code {self._process.exitcode})"
                )
        if success:
            os.replace(self.part, self.path)
            return self.path
        return self.part

    def __enter__(self) -> TraceWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        self.close(success=exc_type is None)


def _plain(value: object) -> object:
    """A numpy scalar that reached a record (an outside agent's action, say) as its Python
    number: what the trace's encoder can write."""
    if isinstance(value, np.generic):
        return value.item()
    raise NotImplementedError(f"a record holds a {type(value).__name__}, which cannot be traced")


class _InProcessTraceWriter(TraceWriter):
    """A :class:`TraceWriter` in a daemon process: the records go to :class:`_Core` here."""

    def _start(self, scenario: Scenario, seed: int, mode: str) -> None:
        self._core = _Core(self.path, scenario, seed=seed, mode=mode)

    def __call__(self, record: ev.Record) -> None:
        self._core.handlers[type(record)](record)

    def slice_ended(self, t_ms: int) -> None:
        pass  # every record is written as it comes
