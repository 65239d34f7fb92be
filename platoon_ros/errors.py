"""The one error root of platoon_ros.

Every error the package raises on purpose derives from :class:`PlatoonError`, and
``str(err)`` is always one line meant for the user. :class:`InputError` is bad input
(a file, a flag, a message from the network): the CLI prints it and exits with status 2.

This module imports nothing, so every layer (``model/`` included) may import it.
"""

from __future__ import annotations


class PlatoonError(Exception):
    """Root of every error platoon_ros raises on purpose; ``str(err)`` is one line."""


class InputError(PlatoonError, ValueError):
    """Bad input: a scenario, a file, a flag or a message. One line, exit status 2."""
