"""Stopping a command: Ctrl-C and SIGTERM as a request its runs check between slices
(:class:`StopFlag`), and a Ctrl-C remembered even where Python swallows its exception."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator
from typing import Any


class _CtrlC:
    seen = False  # since the command started (watch_interrupts)


def _interrupt(signum: int, frame: object) -> None:
    _CtrlC.seen = True
    raise KeyboardInterrupt


@contextlib.contextmanager
def watch_interrupts() -> Iterator[None]:
    """While a command runs, Ctrl-C raises KeyboardInterrupt, as Python's own handler does,
    and is remembered. Python swallows an exception raised in a finalizer or a weakref
    callback ("Exception ignored in ..."): a Ctrl-C landing there would let the command go on
    and exit 0. Remembered, it still stops the next :class:`StopFlag` at once and makes the
    exit 130. The handler before is put back at the end (a caller of ``cli.main``'s own)."""
    _CtrlC.seen = False
    previous = None
    with contextlib.suppress(ValueError):  # not the main thread: signals are its business
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            previous = signal.signal(signal.SIGINT, _interrupt)
    try:
        yield
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)
        _CtrlC.seen = False


def interrupted() -> bool:
    """Whether Ctrl-C was pressed since :func:`watch_interrupts` (handled or swallowed)."""
    return _CtrlC.seen


class StopFlag:
    """Turns SIGINT/SIGTERM into a request the run checks between slices."""

    def __init__(self) -> None:
        self.requested = _CtrlC.seen  # a Ctrl-C swallowed before: stop at the first check
        self.count = int(self.requested)  # a sweep abandons its runs in flight on the second
        self._previous: dict[int, Any] = {}

    def __enter__(self) -> StopFlag:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum: int, frame: object) -> None:
        self.requested = True
        self.count += 1
        if signum == signal.SIGINT:
            _CtrlC.seen = True

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def __call__(self) -> bool:
        return self.requested
