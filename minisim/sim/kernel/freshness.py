"""Keeping numba's on-disk cache of the compiled loop true to the source.

numba checks a cached function against its own file only: the loop (``loop.py``) compiled
with an earlier ``rules.py`` or ``learners.py`` inlined would load unchanged after a change of
those files alone (a ``git pull`` that touches only them), and run the old rules. So the
digest of every source file of the package, with numba's version, is kept beside the cache;
when it differs, the loop's cache index is emptied (``FunctionCache.flush``) and the next call
compiles it again.
"""

from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

#: The file beside numba's cache that holds the digest its entries were compiled from.
STAMP = "minisim-kernel.digest"


def source_digest(folder: Path) -> str:
    """The digest of every ``.py`` file in ``folder`` and of numba's version."""
    import numba

    h = hashlib.sha256(numba.__version__.encode())
    for path in sorted(folder.glob("*.py")):
        h.update(path.name.encode())
        h.update(path.read_bytes())
    return h.hexdigest()


def keep_fresh(dispatcher: object, folder: Path) -> bool:
    """Empty ``dispatcher``'s cache if it may have been compiled from other sources than
    ``folder``'s; True if it did. A cache that cannot be read or written is left to numba."""
    cache = getattr(dispatcher, "_cache", None)
    path = getattr(cache, "cache_path", None)
    if path is None:  # no cache (cache=False, or a numba without this attribute)
        return False
    stamp = Path(path) / STAMP
    digest = source_digest(folder)
    try:
        if stamp.read_text(encoding="ascii") == digest:
            return False
    except OSError:
        pass
    cache.flush()  # type: ignore[union-attr]
    with contextlib.suppress(OSError):
        stamp.write_text(digest, encoding="ascii")
    return True
