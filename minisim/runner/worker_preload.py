"""What the worker pools' fork server imports before it forks any worker (its only preload
module): minisim's runner and the compiled loop, so that no worker pays for them.

Ctrl-C in a terminal reaches the whole process group, the fork server too. CPython's fork
server ignores SIGINT only once its preload is done, and loading the loop takes about half a
second (half a minute on a first run, when numba compiles it): a Ctrl-C then killed the
server with a traceback, and the command failed on the dead server instead of stopping with
exit 130. So the imports run with SIGINT and SIGTERM ignored; the command decides what stops,
and the server ends with it. SIGTERM is given back afterwards: workers forked from the server
inherit it, and a pool abandoned at a stop terminates them with it.
"""

import signal

_saved = {sig: signal.signal(sig, signal.SIG_IGN) for sig in (signal.SIGINT, signal.SIGTERM)}
try:
    import minisim.runner  # noqa: F401  (imported for every worker to inherit)
    import minisim.runner.summary  # noqa: F401
    import minisim.sim.simulation  # noqa: F401
    from minisim.sim.kernel import warm

    warm()  # the compiled loop, both of its forms
finally:
    signal.signal(signal.SIGTERM, _saved[signal.SIGTERM])  # SIGINT: the server ignores it
