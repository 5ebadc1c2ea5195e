"""Standard variates served from blocks of one Generator: every random stream of a run (each
learner, each person, each sensor, behaviour durations) is one of these.

A scalar ``Generator.random()`` costs ~0.5 µs, most of it call overhead; drawing 1024 at a time and
handing them out from a Python list costs ~70 ns each. The stream stays deterministic given the
Generator's seed: blocks are drawn in the order the owner consumes them. A leaf module (numpy only)
so the generic learners and the household share it without depending on each other.
"""

from __future__ import annotations

from collections.abc import Iterator
from operator import length_hint

import numpy as np

BLOCK = 1024


class RandomBlocks:
    """Serves ``uniform()`` in [0, 1), ``normal()`` ~ N(0, 1) and ``exponential(mean)`` from blocks
    of ``rng``; each kind has its own block, filled only when first needed."""

    __slots__ = ("_block", "_exponentials", "_normals", "_rng", "_uniforms")

    def __init__(self, rng: np.random.Generator, block: int = BLOCK) -> None:
        if block < 1:
            raise ValueError(f"block must be >= 1, got {block}")
        self._rng = rng
        self._block = block
        # Lazily filled so that a learner that never draws normals never consumes them.
        self._uniforms = iter(())
        self._normals = iter(())
        self._exponentials = iter(())

    def uniform(self) -> float:
        """Next uniform in [0, 1)."""
        try:
            return next(self._uniforms)
        except StopIteration:
            self._uniforms = iter(self._rng.random(self._block).tolist())
            return next(self._uniforms)

    def normal(self) -> float:
        """Next standard normal."""
        try:
            return next(self._normals)
        except StopIteration:
            self._normals = iter(self._rng.standard_normal(self._block).tolist())
            return next(self._normals)

    def exponential(self, mean: float) -> float:
        """Next exponential variate with the given mean."""
        try:
            return mean * next(self._exponentials)
        except StopIteration:
            self._exponentials = iter(self._rng.standard_exponential(self._block).tolist())
            return mean * next(self._exponentials)

    # A hot loop that knows how many variates it may take can skip the method call (~55 ns of
    # ~80 ns per draw): these hand out an iterator to draw from with the builtin ``next()``
    # (cheaper to call than a bound ``__next__``): the current block's own when it still holds
    # ``n`` variates, else one that calls the method for each draw, so which numbers come out,
    # and when blocks are drawn from the Generator, stay exactly as with the method.

    def uniforms(self, n: int) -> Iterator[float]:
        """An iterator over the next uniforms, fast when at most ``n`` are taken from it."""
        it = self._uniforms
        return it if length_hint(it) >= n else iter(self.uniform, None)

    def normals(self, n: int) -> Iterator[float]:
        """An iterator over the next normals, fast when at most ``n`` are taken from it."""
        it = self._normals
        return it if length_hint(it) >= n else iter(self.normal, None)
