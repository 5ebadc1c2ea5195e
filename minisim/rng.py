"""Random streams: one ``numpy.random.Generator`` per source of randomness, all spawned from the
run's single ``SeedSequence``, each serving its draws from blocks.

Each source has a fixed spawn key (below), so adding a person, changing a learner or a perception
setting never shifts the numbers any other source sees (common random numbers across twins and
across sweeps). A person's or a learner's key comes from its name (:func:`name_key`, a CRC32):
two names with the same key would share a stream, so the scenario refuses them
(:func:`same_key`).

Blocks (:class:`RandomBlocks`): a scalar ``Generator.random()`` costs ~0.5 µs, most of it call
overhead; drawing 1024 at a time and handing them out from a Python list costs ~70 ns each. The
stream stays deterministic given the Generator's seed: blocks are drawn in the order the owner
consumes them. A leaf module (numpy only) so the generic learners and the household share it
without depending on each other.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable, Iterator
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

    @property
    def rng(self) -> np.random.Generator:
        """The Generator the blocks are drawn from: a compiled loop (:mod:`minisim.sim.kernel`)
        that draws the same blocks, in the same order, continues this stream exactly."""
        return self._rng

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


#: A run's random stream (the name the household and the sensors use).
Stream = RandomBlocks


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


def name_key(name: str) -> int:
    """A stable spawn key for a named component (a person, a learner). A CRC32: every stream
    of every earlier result keeps its numbers, and two names with the same key (about one pair
    in four billion, e.g. "plumless" and "buckeroo") are refused by :func:`same_key`."""
    return zlib.crc32(name.encode())


def same_key(names: Iterable[str]) -> tuple[str, str] | None:
    """The first two distinct names, in order, whose :func:`name_key` is the same: they would
    draw the same random numbers, so neither's stream would be its own."""
    first: dict[int, str] = {}
    for name in names:
        key = name_key(name)
        other = first.setdefault(key, name)
        if other != name:
            return other, name
    return None


#: The sensors and their two noise processes, in spawn-key order.
SENSORS = ("user", "music")
NOISES = ("miss", "false")


class Streams:
    """Every random stream of a run with one seed, by what it is for: the one place a
    component gets its randomness from, so each source has its own stream and no caller
    spells a spawn key."""

    __slots__ = ("_root", "seed")

    def __init__(self, seed: int) -> None:
        self.seed = seed
        self._root = root(seed)

    def durations(self) -> Stream:
        """The behaviours' durations (D-5, D-20)."""
        return stream(child(self._root, DURATIONS))

    def person(self, name: str) -> Stream:
        """One person's comings and goings."""
        return stream(child(self._root, PEOPLE, name_key(name)))

    def perception(self, sensor: str, noise: str) -> Stream:
        """One sensor's missed (``"miss"``) or false (``"false"``) detections."""
        return stream(child(self._root, PERCEPTION, SENSORS.index(sensor), NOISES.index(noise)))

    def person_misses(self, name: str) -> Stream:
        """The detector's misses of one person (D-28): a stream of its own, so giving a
        person their perception moves no other draw."""
        return stream(child(self._root, PERCEPTION, len(SENSORS), name_key(name)))

    def learner(self, lid: str) -> np.random.Generator:
        """A learner's own choices (exploration, planning)."""
        return generator(child(self._root, LEARNERS, name_key(lid)))
