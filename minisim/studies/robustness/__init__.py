"""The robustness study (``minisim study``): how far each learner ends from the best policy of
its world, for every perception setting of a grid, with paired learner differences and
baselines (:mod:`.file` reads the study file, :mod:`.households` names the three disjoint sets
of households, :mod:`.learning` runs the learners with checkpoints, :mod:`.values` values
policies with a cache, :mod:`.oracle` finds each world's best policy, :mod:`.analysis` turns
values into regret, :mod:`.report` and :mod:`.plot` write the results)."""
