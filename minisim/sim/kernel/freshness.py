"""Keeping numba's on-disk cache of the compiled loop true to the source.

numba checks a cached function against its own file only: the loop (``loop.py``) compiled
with an earlier ``rules.py`` or ``learners.py`` inlined, or a rule compiled with an earlier
constant of ``layout.py``, would load unchanged after a change of those files alone (a ``git
pull`` that touches only them), and run the old rules (or, with an old slot number, write
where it should not). So the digest of every source file of the package, with numba's
version, is kept beside the cache; when it differs, the cache index of every compiled function
of the package is emptied (``FunctionCache.flush``) and the next call compiles them again.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from collections.abc import Iterable
from importlib.metadata import version
from pathlib import Path
from types import ModuleType

#: The file beside numba's cache that holds the digest its entries were compiled from.
STAMP = "minisim-kernel.digest"
#: The compiled code's sources: this package's files, and the constants it reads elsewhere.
FOLDER = Path(__file__).parent
EXTRA = (FOLDER.parents[1] / "model" / "spaces.py",)  # N_ACTIONS, N_STATES


def source_digest(folder: Path, *extra: Path) -> str:
    """The digest of every ``.py`` file in ``folder``, of the ``extra`` files (constants the
    compiled code reads from elsewhere) and of numba's version."""
    h = hashlib.sha256(version("numba").encode())  # without importing numba (0.1 s)
    for path in [*sorted(folder.glob("*.py")), *extra]:
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def keep_fresh(modules: Iterable[ModuleType], folder: Path, *extra: Path) -> bool:
    """Empty the cache of every numba function of ``modules`` if any may have been compiled
    from other sources than ``folder``'s and ``extra``'s; True if it did. A cache that cannot
    be read or written is left to numba.

    One stamp per cache folder: call it once, for every module compiled there. A process
    still running older sources may yet save its compilations under the new stamp; the next
    change of the sources empties them again."""
    caches = [
        obj._cache
        for module in modules
        for obj in vars(module).values()
        if hasattr(obj, "py_func") and getattr(getattr(obj, "_cache", None), "cache_path", None)
    ]
    if not caches:  # no cache (cache=False, or a numba without these attributes)
        return False
    stamp = Path(caches[0].cache_path) / STAMP
    digest = source_digest(folder, *extra)
    try:
        if stamp.read_text(encoding="ascii") == digest:
            return False
    except OSError:
        pass
    for cache in caches:
        with contextlib.suppress(OSError):  # a read-only cache: numba's own checks then
            cache.flush()
    with contextlib.suppress(OSError):
        stamp.write_text(digest, encoding="ascii")
    return True


def compiled() -> bool | None:
    """Whether numba's cache beside the sources holds the loop compiled from them (False: the
    next process that runs it compiles it, about half a minute); None if numba caches it
    elsewhere (``NUMBA_CACHE_DIR``, or a package folder it cannot write), so nobody knows."""
    cache = FOLDER / "__pycache__"
    if os.environ.get("NUMBA_CACHE_DIR") or not os.access(FOLDER, os.W_OK):
        return None
    try:
        fresh = (cache / STAMP).read_text(encoding="ascii") == source_digest(FOLDER, *EXTRA)
    except OSError:
        return False
    return fresh and any(cache.glob("loop.run-*.nbi"))
