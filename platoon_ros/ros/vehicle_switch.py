"""A vehicle node's controller schedule (``model.schedule``): at each of its switch steps the
vehicle runs its new law, with the new law's fallback watch and memory starting afresh.

The vehicle subscribes from the start to the inputs of every law its schedule gives it
(``model.vehicle.inputs_of``); the world records the ``controller_switched`` event.
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model import schedule
from platoon_ros.model import vehicle as vehicle_model
from platoon_ros.model.degradation import FallbackWatch, triggers
from platoon_ros.model.faults import ReceiverLimits
from platoon_ros.model.platoon import Platoon


class LawSwitch:
    """The switch steps of one vehicle; :meth:`at` reconfigures its ``VehicleController`` there."""

    def __init__(self, controller: Any, p: Platoon, vehicle_id: int, limits: dict[int, ReceiverLimits]):
        self.c, self.p, self.vid, self.limits = controller, p, vehicle_id, limits
        self.steps = [k for k in schedule.switch_steps(p) if vehicle_id in schedule.switching_at(p, k)]
        self.next = 0  # index of the next switch step

    def at(self, step: int) -> None:
        """Before answering ``step``: from a switch step on, the controller runs the law active then."""
        if self.next >= len(self.steps) or step < self.steps[self.next]:
            return
        while self.next < len(self.steps) and self.steps[self.next] <= step:
            self.next += 1
        c, p, vid = self.c, self.p, self.vid
        own, own_k = vehicle_model.law_of(p, vid, step=step)
        c.own_law, c.own_memory = own.name, bool(own.memory)
        c.memory.clear()  # the new law's state starts at 0 (as the engine's Fleet of the new segment)
        c.plans.clear()  # the plans of the stretch before (a law's parameters may change with it)
        c.watch, c.fallback_inputs = None, ()
        senders = triggers(own, p.ring, vid, p.count)
        if senders:
            runs = own.fallback(own_k)
            assert runs is not None  # a law with trigger senders has a fallback (triggers())
            c.watch = FallbackWatch(own, runs[0].name, {k: self.limits[k] for k in senders})
            road = "ring" if p.ring else "open"
            c.fallback_inputs = vehicle_model.senders_of(runs[0], road, vid, p.count)
