"""The household as data and draws: who is home when (scripted routines with jitter, Poisson
arrivals), drawn from each person's own stream; :mod:`minisim.sim` turns them into processes."""
