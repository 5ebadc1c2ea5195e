"""The preload of the workers of ``--dask local`` (Dask's LocalCluster): they ignore SIGINT.

Ctrl-C in a terminal reaches the whole process group, the cluster's worker processes too, and
each printed its KeyboardInterrupt's traceback while the command itself stopped. The command
decides what stops and closes its workers. (Started from the ``minisim`` script, a worker
ignores SIGINT from its first import of the script, :mod:`minisim.console`; this preload is
for ``python -m minisim``, whose main module a spawned child does not import again.)
"""

import signal

signal.signal(signal.SIGINT, signal.SIG_IGN)
