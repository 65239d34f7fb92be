"""The copies the world publishes under faults: a corruption, one copy of a broadcast, a rejection."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Corruption:
    value: str  # nan | inf | jump | future_stamp | past_stamp
    field: str  # position | velocity
    magnitude: float | None  # metres (jump) or seconds (stamps)
    fault: int  # index in the faults list


@dataclass(frozen=True)
class Copy:
    """One copy of sender k's broadcast that the world publishes at a slot, in publishing order."""

    step: int  # the step it describes (negative: pre-start extrapolation)
    stamp: float  # s, as the receivers see it (clock skew included)
    corruption: Corruption | None
    extra: str | None = None  # None for the slot's regular copy, else 'duplicate' | 'reordered'


def corrupt(c: Corruption | None, stamp: float, position: float, velocity: float) -> tuple[float, float, float]:
    """(stamp, position, velocity) of a copy as the world sends it under corruption ``c``."""
    if c is None:
        return stamp, position, velocity
    bad = {"nan": math.nan, "inf": math.inf}
    if c.value in bad:
        return (stamp, bad[c.value], velocity) if c.field == "position" else (stamp, position, bad[c.value])
    m = c.magnitude
    assert m is not None  # a jump and the stamp corruptions carry one (validated)
    if c.value == "jump":
        return stamp, position + m, velocity
    if c.value == "future_stamp":
        return stamp + m, position, velocity
    return stamp - m, position, velocity


@dataclass(frozen=True)
class Rejection:
    slot: int
    sender: int
    step: int
    reason: str
