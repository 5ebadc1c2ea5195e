"""The people's comings and goings as a SimPy process, along the presence intervals that
:mod:`minisim.household.people` draws."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import simpy


def person_process(
    env: simpy.Environment,
    spans: Iterator[tuple[int, int]],
    on_change: Callable[[bool], None],
):
    """SimPy process: arrive and leave along ``spans`` (``on_change(True)`` on arrival)."""
    for arrive, leave in spans:
        if arrive > env.now:
            yield env.timeout(arrive - env.now)
        on_change(True)
        yield env.timeout(leave - env.now)
        on_change(False)
