"""Imported by the worker pools' fork server: the compiled loop loaded (from numba's cache, or
compiled if there is none yet) once, before any worker is forked, so that no worker pays for
it (about 0.4 s each, or the whole compilation on a fresh install)."""

from minisim.sim.kernel import warm

warm()
