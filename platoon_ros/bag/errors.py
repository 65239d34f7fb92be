"""The bag's errors: bad input (exit 2) and a failed write (exit 1)."""

from __future__ import annotations

from platoon_ros.errors import InputError, PlatoonError


class BagError(InputError):
    """A bag that cannot be read, or an output a bag cannot be written to as asked (bad input: exit 2);
    ``str(err)`` is a one-line explanation."""


class BagWriteFailed(PlatoonError):
    """Writing the bag failed (a full disk, an I/O error; not bad input: exit 1); the complete chunks
    stay readable."""
