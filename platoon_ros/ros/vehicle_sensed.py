"""A vehicle node's own sensor with ``world.engine: sumo`` and background traffic.

The world publishes, for every follower i and every step j, ``vehicle_<i>/sensed`` (a
``platoon_msgs/VehicleState``): with ``header.frame_id`` the SUMO id of a non-member that SUMO has
ahead of vehicle i (a human who cut in), its position (x_i + the head-to-head gap), velocity and
acceleration; with an empty ``frame_id`` when vehicle i's platoon predecessor is ahead (the other
fields are then 0 and unused). Vehicle i answers step j only once it holds slot j of it; while a
non-member is ahead it evaluates its law (or its fallback, ``world.cut_in_policy``) on that sensed
predecessor with ``sumo.sensed.command_on``, the function the in-process engine uses (the same
bits). Like every input, the topic is bound to the world's publisher (``vehicle_intake``); a copy
that does not decode, names another vehicle, lies beyond the run, is older than the step being
answered or carries a non-finite sensed value is refused and changes nothing.
"""

from __future__ import annotations

import math
from typing import Any

from platoon_ros.model.platoon import Platoon
from platoon_ros.model.spec import Scenario
from platoon_ros.ros import wire
from platoon_ros.ros.interface import sensed_topic

SENSED = -1  # the intake's key of this topic (0: the ego state, k > 0: sender k's broadcast)
KEEP = 4  # slots held at most (in lockstep one is in flight; the rest bound a realtime backlog)


def senses(scenario: Scenario, p: Platoon, vehicle_id: int) -> bool:
    """Whether vehicle ``vehicle_id`` gets a sensed topic: SUMO with traffic, and not the open-road leader."""

    w = scenario.world
    return w.engine == "sumo" and float(w.traffic_flow) > 0 and not (vehicle_id == p.count and not p.ring)


class SensedInput:
    """What vehicle i holds of its ``vehicle_<i>/sensed``: slot -> the sensed vehicle, or None."""

    def __init__(self, sub: Any, vehicle_id: int, last_step: int, policy: str):
        self.sub = sub  # the subscription (None: held by hand)
        self.vehicle_id = vehicle_id
        self.last_step = last_step
        self.policy = policy
        self.slots: dict[int, Any] = {}

    def offer(self, data: Any, next_step: int) -> str | None:
        """Hold one copy from the world; the reason it is refused, or None."""
        from platoon_ros.sumo.world import Sensed

        got = wire.read_vehicle_state(data)
        if got is None:
            return "malformed"
        _stamp, vid, x, v, a, _u, slot, nothing = got
        if vid != self.vehicle_id:
            return "wrong_vehicle"
        if slot > self.last_step:
            return "beyond_run"
        if slot < next_step:
            return "out_of_order"
        if not nothing and not (math.isfinite(x) and math.isfinite(v) and math.isfinite(a)):
            return "not_finite"
        self.slots[slot] = None if nothing else Sensed("", x, v, a)
        while len(self.slots) > KEEP:
            del self.slots[min(self.slots)]
        return None

    def ready(self, step: int) -> bool:
        return step in self.slots

    def command(self, p: Platoon, step: int, x: float, v: float, seen: dict, degraded: bool, acc: float, last: float):
        """(command, law name) on the sensed predecessor of ``step``, or None while the platoon
        predecessor is ahead (the vehicle's own law then runs on its broadcast)."""
        sensed = self.slots.get(step)
        if sensed is None:
            return None
        from platoon_ros.sumo.sensed import command_on

        return command_on(p, self.vehicle_id, x, v, seen, sensed, degraded, self.policy, acc, last)


def sensor_of(node: Any, p: Platoon, vehicle_id: int, scenario: Scenario, state_type: Any, profile: Any):
    """Vehicle ``vehicle_id``'s sensed input, or None when it has none."""
    if not senses(scenario, p, vehicle_id):
        return None

    policy = scenario.world.cut_in_policy
    sub = node.create_subscription(state_type, sensed_topic(vehicle_id), _noop, profile, raw=True)
    return SensedInput(sub, vehicle_id, p.steps, policy)


def _noop(_msg) -> None:
    """Messages are taken by the wait loop, not by callbacks."""
