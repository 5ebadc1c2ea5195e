"""The three sets of households a study uses, disjoint by construction (docs/model.md D-21).

*Learning* households are the seeds of the learners' runs (one twins run per seed, every
learner in its own copy of the same household). *Search* households are where the oracle's
search compares candidate policies. *Evaluation* households are where every value the study
reports is measured: the oracle's, each baseline's and every checkpoint's greedy policy.

Each set is spawned from its own ``SeedSequence([study seed, set tag])``: no seed of one set can
come from another's sequence, and the small seeds ``0..K-1`` that ``minisim evaluate`` and
``minisim oracle`` use are never drawn (63-bit seeds; a collision is checked, not assumed).
Within a set the start days are spread over the week (D-31): in a world whose household starts
by seed (D-30), seven households of a set meet every weekday.
"""

from __future__ import annotations

import attrs
import numpy as np

from minisim.model.config import spread_over_week

#: One tag per set: the sets' sequences differ in their entropy, not only in a spawn key.
_TAGS = {"learning": 0x1EA2, "search": 0x5EA2, "evaluation": 0xE7A1}


def _seeds(seed: int, tag: int, n: int) -> tuple[int, ...]:
    children = np.random.SeedSequence([seed, tag]).spawn(n)
    spawned = [int(c.generate_state(1, np.uint64)[0] >> np.uint64(1)) for c in children]
    return spread_over_week(spawned)  # D-31: a world starting by seed meets every weekday


@attrs.frozen
class Households:
    """The study's learning, search and evaluation seeds."""

    learning: tuple[int, ...]
    search: tuple[int, ...]
    evaluation: tuple[int, ...]

    @classmethod
    def of(cls, seed: int, learning: int, search: int, evaluation: int) -> Households:
        """The sets for a study with ``seed``: raising a count keeps the earlier seeds."""
        out = cls(
            _seeds(seed, _TAGS["learning"], learning),
            _seeds(seed, _TAGS["search"], search),
            _seeds(seed, _TAGS["evaluation"], evaluation),
        )
        sets = [set(out.learning), set(out.search), set(out.evaluation)]
        if sum(map(len, sets)) != len(set().union(*sets)):  # pragma: no cover - p ~ 2^-50
            raise RuntimeError(f"study seed {seed}: two household sets share a seed")
        return out
