"""The receiver side: what a vehicle applies to every incoming broadcast (:func:`validate_broadcast`,
:class:`Receiver`) and the newest slot it may take (:func:`slot_limit`)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from platoon_ros.model.faults.kinds import _EPS


@dataclass(frozen=True)
class ReceiverLimits:
    """What a receiver accepts from one sender. All times in seconds of the receiver's clock.

    ``max_age``: the sender's link delay + jitter + ``safety.stale_after``; ``period``: dt,
    the slack of one broadcast period in the jump check.
    """

    max_age: float
    max_speed: float
    future_tolerance: float
    period: float


class Held(NamedTuple):
    """The message a receiver holds from one sender (a tuple: built for every accepted copy)."""

    stamp: float
    position: float
    velocity: float = math.nan
    acceleration: float = 0.0
    command: float = 0.0


def stamp_rejection(now: float, stamp: float, held_stamp: float | None, limits: ReceiverLimits) -> str | None:
    """The stamp checks of :func:`validate_broadcast` alone: 'future', 'out_of_order', 'stale' or None.

    A stamp equal to the held one is valid (a republished copy of the held message).
    """
    if stamp > now + limits.future_tolerance + _EPS:
        return "future"
    if held_stamp is not None:
        if stamp < held_stamp - _EPS:
            return "out_of_order"
        if stamp <= held_stamp + _EPS:
            return None
    if now - stamp > limits.max_age + _EPS:
        return "stale"
    return None


def slot_limit(next_step: int, ego_step: int | None, last_step: int) -> int:
    """The newest slot a vehicle may take: the world publishes slot j only after it took step
    j - 1's commands (lockstep), so at most the step the vehicle answers next, or its newest ego
    state's step (a restarted vehicle; one behind in realtime); never past the run's last step."""
    newest = next_step if ego_step is None else max(next_step, ego_step)
    return min(newest, last_step)


def slot_rejection(slot: int, limit: int) -> str | None:
    """'ahead' when a copy's slot is past :func:`slot_limit` (a copy that cannot have been sent yet)."""
    return "ahead" if slot > limit else None


def validate_broadcast(
    now: float, stamp: float, position: float, velocity: float, held: Held | None, limits: ReceiverLimits
) -> str | None:
    """Why a receiver must reject this copy of a broadcast, or None if it may use it.

    Reasons, checked in this order: 'not_finite' (NaN or inf anywhere), 'future' (stamp ahead
    of ``now`` by more than the tolerance), 'out_of_order' (older than the held message),
    'stale' (older than ``limits.max_age``; a republished copy of the held message is not
    judged again), 'speed' (|velocity| > max_speed), 'jump' (the position moved farther
    than max_speed allows in the time between the stamps, plus one period).
    """
    if not (math.isfinite(stamp) and math.isfinite(position) and math.isfinite(velocity)):
        return "not_finite"
    reason = stamp_rejection(now, stamp, None if held is None else held.stamp, limits)
    if reason:
        return reason
    if abs(velocity) > limits.max_speed:
        return "speed"
    if held is not None:
        reach = limits.max_speed * (abs(stamp - held.stamp) + limits.period)
        if abs(position - held.position) > reach + 1e-6:  # 1 µm: float round-off of the stamps
            return "jump"
    return None


class Receiver:
    """What a vehicle keeps of one sender's broadcasts: the newest copy that passes
    :func:`validate_broadcast`, and the reason each rejected copy was refused.

    ``offer(now, stamp, position, velocity, acceleration, command)`` once per incoming copy; it returns the
    rejection reason (log it) or None. ``held`` is the message the controller uses.
    """

    def __init__(self, limits: ReceiverLimits):
        self.limits = limits
        self.held: Held | None = None
        self.rejected = 0

    def offer(
        self,
        now: float,
        stamp: float,
        position: float,
        velocity: float,
        acceleration: float = 0.0,
        command: float = 0.0,
    ) -> str | None:
        reason = validate_broadcast(now, stamp, position, velocity, self.held, self.limits)
        if reason is None:
            self.held = Held(stamp, position, velocity, acceleration, command)
        else:
            self.rejected += 1
        return reason
