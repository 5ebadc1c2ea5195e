"""Perception of the user and of the music (MODEL.md §10): missed-detection bursts while the
thing is there, false detections while it is not.

Each sensor carries two independent on/off noise processes, a *miss* process and a *false* process,
alternating exponential gaps and bursts whose long-run burst fraction is the scenario's
``miss_rate`` / ``false_rate``. They run whatever the truth is, and what the robot perceives is

    perceived = (truth and not missing) or (not truth and falsely detecting)

so the noise never depends on what the robot does: twins see the same perception errors (D-13),
and a miss only matters while someone is there. Each process has its own stream, so changing the
false-detection rate leaves the misses as they were.
"""

from __future__ import annotations

from collections.abc import Callable

import simpy

from minisim.config import SensorNoise
from minisim.seeding import Stream


class Sensor:
    """One sensor: the truth, the two noise states and what is perceived.

    ``on_change(perceived)`` is called whenever the perceived value flips.
    """

    __slots__ = ("name", "truth", "missing", "falsely", "perceived", "on_change")

    def __init__(self, name: str, on_change: Callable[[bool], None]) -> None:
        self.name = name
        self.truth = False
        self.missing = False
        self.falsely = False
        self.perceived = False
        self.on_change = on_change

    def _update(self) -> None:
        p = (self.truth and not self.missing) or (not self.truth and self.falsely)
        if p != self.perceived:
            self.perceived = p
            self.on_change(p)

    def set_truth(self, truth: bool) -> None:
        if truth != self.truth:
            self.truth = truth
            self._update()

    def set_missing(self, missing: bool) -> None:
        self.missing = missing
        self._update()

    def set_falsely(self, falsely: bool) -> None:
        self.falsely = falsely
        self._update()


def noise_process(
    env: simpy.Environment,
    fraction: float,
    mean_burst_ms: int,
    stream: Stream,
    set_state: Callable[[bool], None],
):
    """SimPy process: bursts of mean ``mean_burst_ms`` covering ``fraction`` of the time.

    Gaps have mean ``burst * (1 - f) / f`` so the long-run burst fraction is f. Times are rounded
    to whole ms, and a burst lasts at least 1 ms.
    """
    if fraction <= 0:
        return
    mean_gap = mean_burst_ms * (1 - fraction) / fraction
    while True:
        yield env.timeout(round(stream.exponential(mean_gap)))
        set_state(True)
        yield env.timeout(max(1, round(stream.exponential(mean_burst_ms))))
        set_state(False)


def start_noise(
    env: simpy.Environment, sensor: Sensor, noise: SensorNoise, miss: Stream, false: Stream
) -> None:
    """Start the sensor's miss and false-detection processes."""
    env.process(noise_process(env, noise.miss_rate, noise.miss_ms, miss, sensor.set_missing))
    env.process(noise_process(env, noise.false_rate, noise.false_ms, false, sensor.set_falsely))
