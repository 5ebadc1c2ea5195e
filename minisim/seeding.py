"""Random streams: one ``numpy.random.Generator`` per source of randomness, all spawned from the
run's single ``SeedSequence``.

Each source has a fixed spawn key (below), so adding a person, changing a learner or a perception
setting never shifts the numbers any other source sees (common random numbers across twins and
across sweeps). Draws are taken in blocks and handed out one by one: scalar Generator calls cost
~0.5 µs each, a block draw costs a few ns per number, and the sequence stays a pure function of
the seed.
"""

from __future__ import annotations

import numpy as np

# Spawn keys of the run's top-level streams. Never renumber: it would change every result.
PEOPLE = 0
PERCEPTION = 1
DURATIONS = 2
LEARNERS = 3

_BLOCK = 512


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


class Stream:
    """Buffered standard variates from one generator (uniform, normal, exponential).

    Each kind has its own block, refilled from the same generator when exhausted; the values a
    caller gets depend only on the seed and the order of its own requests.
    """

    __slots__ = ("_gen", "_u", "_n", "_e")

    def __init__(self, seq: np.random.SeedSequence) -> None:
        self._gen = generator(seq)
        self._u: list[float] = []
        self._n: list[float] = []
        self._e: list[float] = []

    def uniform(self) -> float:
        """A uniform variate in [0, 1)."""
        if not self._u:
            self._u = self._gen.random(_BLOCK).tolist()
            self._u.reverse()
        return self._u.pop()

    def normal(self) -> float:
        """A standard normal variate."""
        if not self._n:
            self._n = self._gen.standard_normal(_BLOCK).tolist()
            self._n.reverse()
        return self._n.pop()

    def exponential(self, mean: float) -> float:
        """An exponential variate with the given mean."""
        if not self._e:
            self._e = self._gen.standard_exponential(_BLOCK).tolist()
            self._e.reverse()
        return mean * self._e.pop()
