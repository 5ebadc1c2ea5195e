"""Duration distributions (D-5): behaviour lengths and stay lengths are drawn per occurrence.

Each is a small frozen record whose ``sample`` turns standard random variates into an integer
number of milliseconds (simulated time is kept in integer ms, D-1). Draws come from a
:class:`minisim.rng.Stream`, so which distribution is chosen never changes *which* stream
is used, only how many variates are taken from it.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import attrs

if TYPE_CHECKING:
    from minisim.rng import Stream


def _at_least_one(ms: float) -> int:
    # A zero-length behaviour would make the reward's 1/t blow up (Eq. 9): 1 ms is the floor.
    return max(1, round(ms))


@attrs.frozen
class Fixed:
    """Always the same length."""

    value_ms: int

    def sample(self, stream: Stream) -> int:
        return self.value_ms


@attrs.frozen
class Uniform:
    """Uniform between ``low_ms`` and ``high_ms``."""

    low_ms: int
    high_ms: int

    def sample(self, stream: Stream) -> int:
        return _at_least_one(self.low_ms + (self.high_ms - self.low_ms) * stream.uniform())


@attrs.frozen
class LogNormal:
    """Log-normal with the given median and shape ``sigma`` (of the underlying normal)."""

    median_ms: int
    sigma: float

    def sample(self, stream: Stream) -> int:
        return _at_least_one(self.median_ms * math.exp(self.sigma * stream.normal()))


@attrs.frozen
class Exponential:
    """Exponential with the given mean (memoryless stays, burst lengths)."""

    mean_ms: int

    def sample(self, stream: Stream) -> int:
        return _at_least_one(stream.exponential(self.mean_ms))


Distribution = Fixed | Uniform | LogNormal | Exponential
