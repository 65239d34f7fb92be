"""How a run ends: the world's exit statuses, its failures, and its waits' bounds."""

from __future__ import annotations

from platoon_ros.errors import PlatoonError

# 3: the run finished, but faults were seen (injected, or a vehicle that died or went silent)
EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_FAULTS, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
# How long the world waits for a killed vehicle's process to be gone.
KILL_WAIT_S = 5.0
# How long the world waits, after a vehicle process exited on its own, for its launcher's verdict: the
# launcher (the parent, which polls every 0.2 s) knows the exit status, and a crash (status > 0) fails
# the run. Without the wait, a world that no longer waits for anyone ran to the end first (status
# `faults`, while the launcher said `failed`).
VERDICT_WAIT_S = 2.0
# How long, at the end, for outside readers to acknowledge every state and event (flush_observers).
OBSERVER_ACK_S = 5.0


class RunFailed(PlatoonError):
    """The run cannot go on; ``str(err)`` is the one-line reason."""


class Interrupted(PlatoonError):
    """A stop was asked for (a signal): the run ends and its bag is finalized."""
