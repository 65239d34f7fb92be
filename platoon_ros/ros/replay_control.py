"""Pause and resume for ``platoon replay``: the playback clock, the space key and three services.

The services are ``ros2 bag play``'s names on the player's node (``~/pause``, ``~/resume``,
``~/toggle_paused``), with type ``std_srvs/srv/Trigger``: ``rosbag2_interfaces`` (the types
``ros2 bag play`` uses) is not on PyPI. The space key toggles when stdin is a terminal (put in
cbreak mode for the replay and restored after, also on an error).
"""

from __future__ import annotations

import os
import select
import sys
import time
from typing import Any


class PlayClock:
    """Bag time as a function of wall time, at ``rate``, frozen while paused."""

    def __init__(self, rate: float):
        self.rate = rate
        self.paused = False
        self._bag0 = 0
        self._wall0 = time.monotonic()
        self._paused_at: float | None = None

    def start(self, bag_ns: int) -> None:
        """Bag time ``bag_ns`` is now (a pause in force stays in force)."""
        self._bag0, self._wall0 = bag_ns, time.monotonic()
        if self.paused:
            self._paused_at = self._wall0

    def now(self) -> int:
        wall = self._paused_at if self.paused and self._paused_at is not None else time.monotonic()
        return self._bag0 + int((wall - self._wall0) * self.rate * 1e9)

    def wall_until(self, bag_ns: int) -> float:
        """Seconds of wall time until bag time ``bag_ns`` (inf while paused)."""
        if self.paused:
            return float("inf")
        return (bag_ns - self.now()) / 1e9 / self.rate

    def set_paused(self, paused: bool) -> bool:
        """Pause or resume; True if that changed anything."""
        if paused == self.paused:
            return False
        if paused:
            self._paused_at = time.monotonic()
        else:
            if self._paused_at is not None:
                self._wall0 += time.monotonic() - self._paused_at
            self._paused_at = None
        self.paused = paused
        return True


class PauseServices:
    """``~/pause``, ``~/resume``, ``~/toggle_paused`` (std_srvs/Trigger) on ``node``."""

    def __init__(self, node, clock: PlayClock, log):
        from std_srvs.srv import Trigger

        self.clock = clock
        self.log = log
        self._services = [
            node.create_service(Trigger, "~/pause", self._handler(lambda: True)),
            node.create_service(Trigger, "~/resume", self._handler(lambda: False)),
            node.create_service(Trigger, "~/toggle_paused", self._handler(lambda: not clock.paused)),
        ]

    def _handler(self, want):
        def handle(_request, response):
            changed = self.clock.set_paused(want())
            state = "paused" if self.clock.paused else "playing"
            response.success = True
            response.message = state if changed else f"already {state}"
            if changed:
                note(self.log, state)
            return response

        return handle


def note(log, state: str) -> None:
    print(f"{state} (bag time {'frozen' if state == 'paused' else 'running'})", file=log, flush=True)


class Keyboard:
    """The space key toggles pause, when stdin is a terminal. A context manager (restores the terminal)."""

    def __init__(self, clock: PlayClock, log, stream=None):
        self.clock = clock
        self.log = log
        self.stream = sys.stdin if stream is None else stream
        self._saved: list[Any] | None = None  # termios attributes
        self.fd: int | None = None

    def __enter__(self) -> Keyboard:
        try:
            fd = self.stream.fileno()
        except (AttributeError, OSError, ValueError):
            return self
        if not os.isatty(fd):
            return self
        import termios
        import tty

        self._saved = termios.tcgetattr(fd)
        tty.setcbreak(fd)
        self.fd = fd
        print("press space to pause or resume", file=self.log, flush=True)
        return self

    def __exit__(self, *exc) -> None:
        if self._saved is not None and self.fd is not None:
            import termios

            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)
            self._saved, self.fd = None, None

    def poll(self) -> None:
        """Read the keys pressed so far (never blocks)."""
        if self.fd is None:
            return
        while select.select([self.fd], [], [], 0)[0]:
            key = os.read(self.fd, 1)
            if not key:  # the terminal went away
                self.fd = None
                return
            if key == b" ":
                self.clock.set_paused(not self.clock.paused)
                note(self.log, "paused" if self.clock.paused else "playing")
