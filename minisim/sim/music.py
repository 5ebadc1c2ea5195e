"""The music player (docs/model.md §5, D-7): on for ``music_on_ms`` (120 s) after being turned on,
then off by itself. Turning it on while on succeeds and, with ``music_restart`` (D-7's default),
restarts the 120 s; without it the player keeps its current end time.

The player is two timeouts with callbacks, not a SimPy process: the events it queues, and when,
are those of a process that sleeps until the end time (started at the switch on, it first runs
at that instant's URGENT priority, as a process's initialisation does), without a process's
machinery at each of the run's hundreds of switches.
"""

from __future__ import annotations

from collections.abc import Callable

import simpy

from minisim.sim.simpy_fast import call_later, call_urgent, now


class MusicPlayer:
    """The player's truth (on/off); ``on_change(on)`` is called at each switch."""

    __slots__ = ("env", "on", "off_at", "_on_ms", "_restart", "_on_change", "_sleeping", "_wake")

    def __init__(
        self,
        env: simpy.Environment,
        on_ms: int,
        restart: bool,
        on_change: Callable[[bool], None],
    ) -> None:
        self.env = env
        self.on = False
        self.off_at = 0
        self._on_ms = on_ms
        self._restart = restart
        self._on_change = on_change
        self._sleeping = False  # a wake-up is queued: the player will turn itself off
        self._wake = self._sleep  # one bound method for every wake-up

    def turn_on(self) -> None:
        """Switch on now (or restart the 120 s, D-7)."""
        t = now(self.env)
        if self.on:
            if self._restart:
                self.off_at = t + self._on_ms
            return
        self.on = True
        self.off_at = t + self._on_ms
        self._on_change(True)
        if not self._sleeping:
            self._sleeping = True
            # Where a process started now would first run: URGENT, at this instant.
            call_urgent(self.env, 0, self._wake)

    def _sleep(self, _event: object) -> None:
        # Sleep until the current end time; a restart moves it, so sleep again.
        t = now(self.env)
        if t < self.off_at:
            call_later(self.env, self.off_at - t, self._wake)
            return
        self._sleeping = False
        self.on = False
        self._on_change(False)
