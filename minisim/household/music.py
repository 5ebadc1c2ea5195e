"""The music player (docs/model.md §5, D-7): on for ``music_on_ms`` (120 s) after being turned on,
then off by itself. Turning it on while on succeeds and, with ``music_restart`` (D-7's default),
restarts the 120 s; without it the player keeps its current end time.
"""

from __future__ import annotations

from collections.abc import Callable

import simpy


class MusicPlayer:
    """The player's truth (on/off); ``on_change(on)`` is called at each switch."""

    __slots__ = ("env", "on", "off_at", "_on_ms", "_restart", "_on_change", "_timer")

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
        self._timer: simpy.Process | None = None

    def turn_on(self) -> None:
        """Switch on now (or restart the 120 s, D-7)."""
        if self.on:
            if self._restart:
                self.off_at = self.env.now + self._on_ms
            return
        self.on = True
        self.off_at = self.env.now + self._on_ms
        self._on_change(True)
        if self._timer is None or not self._timer.is_alive:
            self._timer = self.env.process(self._auto_off())

    def _auto_off(self):
        # Sleep until the current end time; a restart moves it, so sleep again.
        while self.env.now < self.off_at:
            yield self.env.timeout(self.off_at - self.env.now)
        self.on = False
        self._on_change(False)
