"""The one error root of platoon_ros, and how a value shows in an error message.

Every error the package raises on purpose derives from :class:`PlatoonError`, and
``str(err)`` is always one line meant for the user. :class:`InputError` is bad input
(a file, a flag, a message from the network): the CLI prints it and exits with status 2;
any other ``PlatoonError`` (a run that failed, no free domain) prints one line, exit status 1.

This module imports only the standard library, so every layer (``model/`` included) may
import it. :func:`show` lives here, not in ``untrusted``, for that reason: ``model/``
names values in its messages too.
"""

from __future__ import annotations

import reprlib
from typing import Any

SHOW_CHARS = 80
SHOW_IDS = 8  # ids listed in a message about many vehicles before it summarises

_repr = reprlib.Repr()
_repr.maxlevel, _repr.maxlist, _repr.maxdict, _repr.maxtuple, _repr.maxset = 3, 6, 6, 6, 6
_repr.maxstring, _repr.maxother, _repr.maxlong = SHOW_CHARS, SHOW_CHARS, SHOW_CHARS


class PlatoonError(Exception):
    """Root of every error platoon_ros raises on purpose; ``str(err)`` is one line."""


class InputError(PlatoonError, ValueError):
    """Bad input: a scenario, a file, a flag or a message. One line, exit status 2."""


def show(value: Any, limit: int = SHOW_CHARS) -> str:
    """``repr(value)`` for an error message: never longer than about ``limit`` characters,
    and never walking more than a few levels of a nested value."""
    try:
        text = _repr.repr(value)
    except ValueError:  # an int past Python's digit limit for str()
        text = (
            f"<{type(value).__name__} of about {int(value.bit_length() * 0.30103)} digits>"
            if isinstance(value, int)
            else f"<{type(value).__name__}>"
        )
    return text if len(text) <= limit else text[: limit - 3] + "..."


def show_ids(ids: Any, first: int = SHOW_IDS) -> str:
    """Vehicle ids for a message: ``[1, 2, 3]`` when there are at most ``first``, else the first
    ``first`` and the count, ``[1, 2, 3, 4, 5, 6, 7, 8, ...] (1000 in all)``, so a message about
    a thousand vehicles stays one short line."""
    ids = list(ids)
    if len(ids) <= first:
        return "[" + ", ".join(str(i) for i in ids) + "]"
    return "[" + ", ".join(str(i) for i in ids[:first]) + f", ...] ({len(ids)} in all)"
