"""The ``minisim`` console script and ``python -m minisim``: the command line, with Ctrl-C
during start-up (while the command's modules are imported) an interruption like any other:
exit status 130 and one line, no traceback.

A process that ``multiprocessing`` spawns from the command (Dask's LocalCluster workers)
runs this module again as ``__mp_main__`` before anything else: it ignores SIGINT from there.
A Ctrl-C in the terminal reaches the whole process group; the command decides what stops and
closes its workers, where each worker printed its own KeyboardInterrupt's traceback.
"""

from __future__ import annotations

import sys

# multiprocessing names __main__ __mp_main__ too; a spawned child runs the script again under
# that name, beside its own __main__
if sys.modules.get("__mp_main__", sys.modules.get("__main__")) is not sys.modules.get("__main__"):
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)


def main() -> int:
    try:
        from minisim.cli import main as cli_main
    except KeyboardInterrupt:
        sys.stderr.write("interrupted\n")
        return 130
    return cli_main()
