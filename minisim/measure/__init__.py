"""Measuring runs: metrics on a run's series, streaming tallies, the value of a fixed policy,
and the statistics that compare learners (pure functions, no simulation)."""
