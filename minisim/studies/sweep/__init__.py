"""Sweeps: a scenario over a grid of overrides and seeds (:mod:`.file` reads the sweep
file, :mod:`.runs` runs it, :mod:`.plot` draws its robustness curves)."""
