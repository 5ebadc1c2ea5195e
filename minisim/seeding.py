"""Random streams: one ``numpy.random.Generator`` per source of randomness, all spawned from the
run's single ``SeedSequence``.

Each source has a fixed spawn key (below), so adding a person, changing a learner or a perception
setting never shifts the numbers any other source sees (common random numbers across twins and
across sweeps). Each stream hands out its draws from blocks (:mod:`minisim.random_blocks`).
"""

from __future__ import annotations

import numpy as np

from minisim.random_blocks import RandomBlocks as Stream

# Spawn keys of the run's top-level streams. Never renumber: it would change every result.
PEOPLE = 0
PERCEPTION = 1
DURATIONS = 2
LEARNERS = 3


def root(seed: int) -> np.random.SeedSequence:
    """The run's root sequence for a non-negative integer seed."""
    return np.random.SeedSequence(seed)


def child(parent: np.random.SeedSequence, *keys: int) -> np.random.SeedSequence:
    """The child of ``parent`` at spawn-key path ``keys``, independent of any other child.

    Equivalent to ``parent.spawn(k+1)[k]`` applied along the path, without spawning siblings,
    so the key, not the order of creation, identifies the stream.
    """
    return np.random.SeedSequence(
        entropy=parent.entropy,
        spawn_key=(*parent.spawn_key, *keys),
        pool_size=parent.pool_size,
    )


def generator(seq: np.random.SeedSequence) -> np.random.Generator:
    """A PCG64 generator for ``seq``."""
    return np.random.Generator(np.random.PCG64(seq))


def stream(seq: np.random.SeedSequence) -> Stream:
    """A buffered stream of standard variates for ``seq``."""
    return Stream(generator(seq))
