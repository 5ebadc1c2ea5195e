"""The output policy: what a run may write, checked before it starts, and how it writes it.

Every command that writes files goes through here, so one set of rules holds everywhere:

- a path is checked *before* the run: its folder exists or can be made, is a folder and is
  writable; the name is legal on this file system; it is not an input of the run;
- an existing file is replaced only when it is minisim's own output of the same kind (an MCAP
  trace whose header names minisim as its writer, a summary JSON with minisim's keys) or when
  the user passes ``force``; a non-regular file (a folder, a device, a pipe) never;
- a plot is a PNG whose ``Software`` text chunk names minisim;
- a ``.part`` trace left by a killed run is kept: it is recoverable data (``minisim recover``);
- one writer per output: a command claims each file it will write (:func:`claim`, an exclusive
  ``flock`` on a hidden lock file beside it, ``.NAME.lock``) for as long as it writes, so a second
  command on the same output is refused at its start; a killed command's claim dies with it;
- JSON is written atomically (a temporary file beside it, then a rename): a reader never sees
  half a file, and a failure leaves no ``.tmp`` behind;
- a name derived from user text (a scenario's ``name``) becomes one file-name component.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import re
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from minisim.runner.own_files import (  # re-exported: the kinds are the output policy's words
    CALIBRATED,
    CALIBRATED_MARK,
    CALIBRATION,
    EVALUATION,
    MCAP_MAGIC,
    ORACLE,
    PLOT,
    PNG_MAGIC,
    SUMMARY,
    SWEEP_NUMBERS,
    TRACE,
    is_own,
)

__all__ = [
    "CALIBRATED",
    "CALIBRATED_MARK",
    "CALIBRATION",
    "EVALUATION",
    "MCAP_MAGIC",
    "ORACLE",
    "PLOT",
    "PNG_MAGIC",
    "SUMMARY",
    "SWEEP_NUMBERS",
    "TRACE",
    "is_own",
]

try:  # POSIX: one writer per output
    import fcntl
except ImportError:  # pragma: no cover - Windows: no claims
    fcntl = None  # type: ignore[assignment]


class OutputError(Exception):
    """An output that must not be written (a usage error: exit status 2, nothing written)."""


class OutputBusy(OutputError):
    """Another minisim process holds the output's claim: it is writing it (exit status 2)."""


def safe_component(name: str, fallback: str = "run") -> str:
    """``name`` as a single, portable file-name component: path separators split it, parts made
    only of dots go, control characters become ``_``, leading dots go, and it is cut to 100
    characters (``"../../x"`` -> ``"x"``, ``"/a/b"`` -> ``"a_b"``)."""
    parts = re.split(r"[/\\:]+", re.sub(r"[\x00-\x1f\x7f]", "_", name))
    text = "_".join(p for p in parts if p.strip(". "))
    text = text.lstrip(". ")[:100].rstrip(" .")
    return text or fallback


def _same_file(a: Path, b: Path) -> bool:
    with contextlib.suppress(OSError):
        return a.exists() and b.exists() and os.path.samefile(a, b)
    return False


def _writable_folder(folder: Path, what: str) -> None:
    """``folder`` exists as a writable folder, or can be created (nothing is created here)."""
    probe = folder
    while not probe.exists():
        if probe.is_symlink():
            raise OutputError(f"{folder}: cannot write the {what}: {probe} is a broken link")
        parent = probe.parent
        if parent == probe:
            break
        probe = parent
    if not probe.is_dir():
        raise OutputError(f"{folder}: cannot write the {what}: {probe} is not a folder")
    if not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{folder}: cannot write the {what}: {probe} is not writable")


#: How much longer than an output's name the names of its temporary copy and lock may be.
_TMP_ROOM = len(".4194304.tmp")


def _exists(path: Path) -> bool:
    """``path.exists()``, False for a name the system refuses (too long) instead of raising."""
    try:
        return path.exists()
    except OSError:
        return False


def _legal_name(path: Path, what: str) -> None:
    folder = path.parent
    while not _exists(folder) and folder.parent != folder:
        folder = folder.parent
    try:
        limit = os.pathconf(folder, "PC_NAME_MAX")
    except (OSError, ValueError, AttributeError):
        limit = 255
    *folders, name = path.parts or ("",)
    for part in folders:
        if len(os.fsencode(part)) > limit:  # the bytes the file system stores
            raise OutputError(
                f"{path}: cannot write the {what}: the name {part[:40]!r}... is longer than this "
                f"file system allows ({limit} bytes)"
            )
    # The file itself is first written as NAME.<pid>.tmp and claimed by .NAME.lock: its name
    # must leave room for the longer of the two (a 7-digit pid: 12 bytes more).
    room = limit - _TMP_ROOM
    if len(os.fsencode(name)) > room:
        raise OutputError(
            f"{path}: cannot write the {what}: the name {name[:40]!r}... is longer than "
            f"{room} bytes (this file system allows {limit}, and minisim writes a file through "
            f"a temporary copy {_TMP_ROOM} bytes longer): choose a shorter name"
        )


def check_output(
    path: Path,
    kind: str,
    *,
    inputs: Iterable[Path] = (),
    force: bool = False,
    option: str = "--out",
) -> None:
    """Raise :class:`OutputError` unless ``path`` may receive a new ``kind`` output."""
    what = kind
    _legal_name(path, what)  # first: a name too long is an OSError to every later look
    if busy(path):
        raise _busy(path, option)
    for source in inputs:
        if _same_file(path, Path(source)) or Path(path).absolute() == Path(source).absolute():
            raise OutputError(
                f"{path}: this is an input of the run ({source}); choose another {option}"
            )
    if path.is_symlink() and not path.exists():
        raise OutputError(f"{path}: a broken link; choose another {option}")
    if path.exists():
        if path.is_dir():
            raise OutputError(f"{path}: is a folder; {option} takes a file path")
        if not path.is_file():
            raise OutputError(f"{path}: not a regular file; choose another {option}")
        if not force and not is_own(kind, path):
            article = "an" if what[0] in "aeiou" else "a"
            raise OutputError(
                f"{path}: exists and is not {article} {what} written by minisim; refusing to "
                f"replace it (choose another {option}, or pass --force)"
            )
    _writable_folder(path.parent, what)


def check_trace(path: Path, *, inputs: Iterable[Path] = (), force: bool = False) -> None:
    """A trace path: as :func:`check_output`, plus a killed run's ``.part`` is not replaced."""
    if path.suffix != ".mcap":
        raise OutputError(f"{path}: a trace's name ends in .mcap")
    check_output(path, TRACE, inputs=inputs, force=force)
    part = path.with_name(path.name + ".part")
    # (A .part whose trace is claimed is a live run's: check_output said so.)
    if part.exists() and not force:
        done = (
            f" ({path} is there too: if it was recovered from it, remove the .part)"
            if path.exists()
            else ""
        )
        raise OutputError(
            f"{part}: a killed run's partial trace is there; salvage it with "
            f"`minisim recover {part}`, remove it, or pass --force{done}"
        )


def summary_path(trace: Path, traced: bool) -> Path:
    """Where the summary of a run with trace path ``trace`` goes.

    Beside a written trace, ``X.mcap.summary.json``; without a trace, ``X.summary.json``: so a
    summary never sits beside a trace it does not describe (an older trace at ``X.mcap`` keeps
    its own ``X.mcap.summary.json``).
    """
    if traced:
        return trace.with_name(trace.name + ".summary.json")
    stem = trace.name[: -len(".mcap")] if trace.name.endswith(".mcap") else trace.name
    return trace.with_name(stem + ".summary.json")


def plot_path(source: Path) -> Path:
    """Where the plot of a run's summary or trace goes by default: beside it, named after the
    run it pictures, so a trace and its summary share one plot (``X.mcap`` and
    ``X.mcap.summary.json`` -> ``X.mcap.png``; an untraced ``X.summary.json`` -> ``X.png``)."""
    name = source.name
    for suffix in (".summary.json", ".json"):
        if name.endswith(suffix) and len(name) > len(suffix):
            name = name[: -len(suffix)]
            break
    return source.with_name(name + ".png")


def write_json(path: Path, data: Mapping[str, Any] | list, *, indent: int | None = 2) -> None:
    """Write ``data`` as JSON atomically (as :func:`write_text`), in UTF-8. A path typed under
    an ASCII locale keeps its undecodable bytes as surrogates, which UTF-8 cannot hold: such a
    document is written with JSON's escapes (``\\udcc3``), which read back as the same text."""
    text = json.dumps(data, indent=indent, ensure_ascii=False, default=str)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        text = json.dumps(data, indent=indent, ensure_ascii=True, default=str)
    write_text(path, text + "\n")


def write_text(path: Path, text: str) -> None:
    """Write ``text`` atomically: a temporary file beside it, then a rename, so a reader never
    sees half a file; on failure nothing is left, not even the temporary file. UTF-8 whatever
    the locale (a report naming a non-ASCII scenario under LANG=C); an undecodable byte of a
    typed path is written as U+FFFD."""
    _write_atomic(path, lambda tmp: tmp.write_text(text, encoding="utf-8", errors="replace"))


def write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` atomically (as :func:`write_text`)."""
    _write_atomic(path, lambda tmp: tmp.write_bytes(data))


def write_figure(
    fig: Any, path: Path, *, dpi: int, metadata: Mapping[str, str] | None = None
) -> None:
    """Write a matplotlib figure as a PNG atomically (as :func:`write_text`; drawn in memory
    first): a command interrupted while drawing leaves no half-written picture. Tagged
    ``Software: minisim`` unless ``metadata`` says otherwise, so that a later command knows it
    may replace it (:data:`PLOT`)."""
    from minisim import __version__

    buffer = io.BytesIO()
    tags = {"Software": f"minisim {__version__}", **(metadata or {})}
    fig.savefig(buffer, format="png", dpi=dpi, metadata=tags)
    write_bytes(path, buffer.getvalue())


def _write_atomic(path: Path, write: Callable[[Path], object]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    # The process in the name: two commands writing one file (which claims prevent) would
    # still each rename a whole file of their own, never write into each other's.
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    try:
        write(tmp)
        os.replace(tmp, path)
    except BaseException as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(exc, OSError) and not exc.filename:
            # A failed write() names no file: say which output could not be written.
            raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc
        raise


# --------------------------------------------------------------------------------------------
# Claims: one writer per output


def lock_path(path: Path) -> Path:
    """The lock file of ``path``'s claim: hidden, beside it (``x.mcap`` -> ``.x.mcap.lock``)."""
    return path.with_name(f".{path.name}.lock")


def is_lock_file(path: Path) -> bool:
    """Whether ``path`` is named as a claim's lock file (:func:`lock_path`)."""
    return path.name.startswith(".") and path.name.endswith(".lock")


#: The claims this process holds: lock file -> [descriptor, holders]. A claim taken again in
#: the same process (the command, then its run) is the same claim: flock would refuse it.
_HELD: dict[str, list[int]] = {}

#: How often a busy lock is tried again before the output is said to be busy: a probe
#: (:func:`busy`) holds a shared lock for a moment.
_TRIES, _PAUSE = 5, 0.02


def _key(path: Path) -> str:
    path = Path(path)
    return str(lock_path(Path(os.path.realpath(path.parent)) / path.name))


def _busy(path: Path, option: str) -> OutputBusy:
    return OutputBusy(
        f"{path}: another minisim run is writing it; wait for it to end, or choose another {option}"
    )


def busy(path: Path) -> bool:
    """Whether another process holds ``path``'s claim (a probe: nothing is written)."""
    key = _key(path)
    if fcntl is None or key in _HELD:
        return False
    try:
        fd = os.open(key, os.O_RDONLY | os.O_CLOEXEC)
    except OSError:
        return False  # no lock file: nobody claims it
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        return True
    except OSError:
        return False
    finally:
        os.close(fd)  # and with it the shared lock
    return False


class Claim:
    """Outputs claimed by :func:`claim`, held until :meth:`release` (or the end of a ``with``
    block, or of the process: a killed command's claims end with it)."""

    def __init__(self, keys: list[str], made: Iterable[Path] = ()) -> None:
        self._keys = keys
        self._made = sorted(made, key=lambda p: len(p.parts), reverse=True)  # deepest first

    def release(self) -> None:
        keys, self._keys = self._keys, []
        for key in reversed(keys):
            _release(key)
        made, self._made = self._made, []
        for folder in made:  # made for the lock files and left empty: the command wrote nothing
            with contextlib.suppress(OSError):
                folder.rmdir()

    def __enter__(self) -> Claim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()


def claim(paths: Iterable[Path | None], *, option: str = "--out") -> Claim:
    """Claim every path of ``paths`` (None ones skipped) for this process, or raise
    :class:`OutputBusy` (naming the output, ``option`` in the advice) holding none of them.

    A claim is an exclusive ``flock`` on the output's lock file (:func:`lock_path`), made with
    its folder if need be. Child processes forked while it is held hold it too (a trace's
    writing process: its ``.part`` stays claimed until it has finished it). Released, the lock
    file is removed first, so a command that opened it just before finds it gone and takes a
    fresh one.
    """
    taken: list[str] = []
    made: set[Path] = set()  # the folders that did not exist: removed again if left empty
    try:
        for path in paths:
            if path is not None:
                folder = Path(path).absolute().parent
                while not folder.exists() and folder != folder.parent:
                    made.add(folder)
                    folder = folder.parent
                taken.append(_acquire(Path(path), option))
    except BaseException:
        Claim(taken, made).release()
        raise
    return Claim(taken, made)


def _acquire(path: Path, option: str) -> str:
    key = _key(path)
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        return key
    if fcntl is None:  # pragma: no cover - Windows
        _HELD[key] = [-1, 1]
        return key
    while True:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(key, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
        except OSError:
            # No lock file can be made there (a read-only disk, a name at the length limit):
            # nothing to hold; writing the output says what is wrong, if anything is.
            _HELD[key] = [-1, 1]
            return key
        try:
            _lock(fd)
        except BlockingIOError:
            os.close(fd)
            raise _busy(path, option) from None
        except BaseException:
            os.close(fd)
            raise
        try:
            current = os.path.samestat(os.fstat(fd), os.stat(key))
        except FileNotFoundError:
            current = False
        if current:
            _HELD[key] = [fd, 1]
            return key
        os.close(fd)  # its holder released it (and removed the file) meanwhile: again


def _lock(fd: int) -> None:
    for attempt in range(_TRIES):
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            return
        except BlockingIOError:
            if attempt == _TRIES - 1:
                raise
            time.sleep(_PAUSE)


def _release(key: str) -> None:
    held = _HELD[key]
    held[1] -= 1
    if held[1] > 0:
        return
    del _HELD[key]
    if held[0] >= 0:
        with contextlib.suppress(OSError):
            os.unlink(key)
        os.close(held[0])
