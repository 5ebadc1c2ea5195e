"""The batched drive points (minisim.trace.kinks) are the segment-by-segment rule's, message for
message: both fed the same random segment chains through a real writer core, their buffers
compared byte for byte."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import LOCKDOWN

from minisim.scenario import load_scenario
from minisim.trace.core import _Core
from minisim.trace.last_hour import LastHour
from minisim.trace.overview import Overview
from minisim.trace.robot_state import _Robot, _Segment


def _chain(rng: np.random.Generator, lo, hi, ideals, n: int) -> list[tuple[_Segment, int]]:
    """``n`` segments of one robot: mostly continuing the path (the value at a segment's
    start is where the previous one's rate took it), sometimes a jump; values often on a
    bound or an ideal, rates of every sign and size, often unchanged from the segment before
    (a record changes some rates), spans of 1 to 400 ticks; and drives that reach their ideal
    exactly at a segment's end and go on at the same rate (a deficit turning at a start)."""
    values = [int(rng.integers(a, b + 1)) for a, b in zip(lo, hi, strict=True)]
    rates = [0] * 6
    out = []
    special = [*lo, *hi, *ideals]
    for _ in range(n):
        span = int(rng.integers(1, 401))
        for i in range(6):
            if rng.random() < 0.3:
                continue  # this rate goes on as before
            scale = (hi[i] - lo[i]) // int(rng.choice([3, 50, 1000, 100000]))
            rates[i] = 0 if rng.random() < 0.25 else int(rng.integers(-scale, scale + 1))
        i = int(rng.integers(4))
        if rates[i] and rng.random() < 0.3:  # onto the ideal exactly at the segment's end
            start = ideals[i] - span * rates[i]
            if lo[i] <= start <= hi[i]:
                values[i] = start
        out.append((_Segment(0, tuple(values), tuple(rates)), span))
        values = [
            min(max(v + span * r, a), b) for v, r, a, b in zip(values, rates, lo, hi, strict=True)
        ]
        if rng.random() < 0.2:
            i = int(rng.integers(6))
            values[i] = int(rng.choice(special if rng.random() < 0.5 else [lo[i], hi[i]]))
            values[i] = min(max(values[i], lo[i]), hi[i])
    tick = 0
    for seg, span in out:
        seg.tick = tick
        tick += span
    return out


@pytest.mark.slow
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("interior", [False, True], ids=["paper ideals", "interior ideals"])
def test_batched_points_are_the_segment_by_segment_rule(tmp_path, seed, interior):
    """Table 1's ideals lie on a bound: a deficit never turns. Ideals inside the
    range exercise the rules for a drive crossing its ideal, and a deficit turning at a
    segment's start."""
    scenario = load_scenario(LOCKDOWN, {"duration": "1h"})
    buffers = []
    for batched in (False, True):
        core = _Core(tmp_path / f"{batched}.mcap", scenario, seed=0, mode="shared")
        if interior:
            core._ideal = [30_000_000, 50_000_000, 12_345_678, 99_000_000]
            core._ideal_a = np.array(core._ideal)
        robot = core._robots["robot"] = _Robot("robot", 0, Overview([], core._ideal, None))
        core._robot_list.append(robot)
        robot.drives, robot.stimuli = 1, 2
        robot.last_hour = LastHour(3, core._t0, scenario.start)
        rng = np.random.default_rng(seed)
        chain = _chain(rng, core._lo, core._hi, core._ideal, 300)
        for j, (seg, span) in enumerate(chain):
            if batched:
                core._defer_segment(robot, seg, seg.tick + span)
                if j % 37 == 36:  # batches of several sizes: each chained to the one before
                    core._points_of_deferred()
            else:
                core._close_segment(robot, seg, seg.tick + span)
        core._points_of_deferred()
        buffers.append((sorted(core._buffer, key=lambda m: m[0]), robot.overview.points()))
        core._buffer = []  # synthetic channel ids: not for a file
        core.finish()
    (scalar, scalar_points), (batched, batched_points) = buffers
    assert len(scalar) > 600  # points at many kinds of kinks, not an empty agreement
    assert batched == scalar
    # The overview's copy of the path: the same points.
    assert len(scalar_points) > 300
    assert np.array_equal(batched_points, scalar_points)
