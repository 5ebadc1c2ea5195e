"""Calibration: fit open parameters to some claims, validate on the others
(:mod:`.file` reads the calibration file, :mod:`.fit` searches, :mod:`.report` writes)."""
