"""Many runs with a purpose: the oracle, sweeps, the reproduction of the paper's claims,
calibration (and the robustness study). Each asks the runner for runs and reports on them."""
