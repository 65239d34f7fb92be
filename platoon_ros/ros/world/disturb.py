"""``/world/disturb``: an operator's disturbances, queued as they arrive and applied at the next
step's start (``RuntimeDisturbances``, a part of ``WorldNode`` like ``WorldIntake``).

A request is one YAML disturbance (``ros.intake.disturbance``: bounded, validated like the
scenario's own, physically bounded, not in the past). At most ``MAX_QUEUED_DISTURBANCES`` wait
for a step; every refusal is an event naming the sender, and none stops the run.
"""

from __future__ import annotations

import math

import numpy as np
import yaml

from platoon_ros.model.disturbances import DisturbancePlan
from platoon_ros.ros import intake
from platoon_ros.ros.interface import INFO
from platoon_ros.ros.world.state import WorldState

MAX_QUEUED_DISTURBANCES = 64


class RuntimeDisturbances(WorldState):
    def _take_disturbances(self, j: int) -> None:
        """Queue ``/world/disturb`` requests (parsed and applied at the next step's start)."""
        for data, gid in self._within_budget(self.sub_disturb, "disturb", self.disturb_topic, j):
            if len(self.queued_disturbances) >= MAX_QUEUED_DISTURBANCES:
                self._refused(
                    j,
                    INFO,
                    "disturbance_rejected",
                    0,
                    math.nan,
                    self.disturb_topic,
                    gid,
                    f"more than {MAX_QUEUED_DISTURBANCES} requests wait for the next step",
                )
                continue
            self.queued_disturbances.append((bytes(data), gid))

    def _apply_runtime_disturbances(self, j: int) -> None:
        """``/world/disturb`` messages: one YAML disturbance each (``intake.disturbance``:
        bounded, validated like the scenario's, physically bounded); a refusal is reported
        with its reason cut short, and never stops the run."""
        queued, self.queued_disturbances = self.queued_disturbances, []
        for data, gid in queued:
            try:
                ev = intake.disturbance(intake.string(data, what="request"), self.s, j)
            except intake.InputError as err:
                self._refused(j, INFO, "disturbance_rejected", 0, math.nan, self.disturb_topic, gid, str(err))
                continue
            except Exception as err:  # noqa: BLE001 - defensive: a request is refused, never fatal
                self._refused(
                    j,
                    INFO,
                    "disturbance_rejected",
                    0,
                    math.nan,
                    self.disturb_topic,
                    gid,
                    f"refused ({type(err).__name__})",
                )
                continue
            add = DisturbancePlan([ev], self.n, self.steps, self.p.dt)
            d = self.dist
            d.velocity = np.where(np.isfinite(add.velocity), add.velocity, d.velocity)
            d.acceleration = np.where(np.isfinite(add.acceleration), add.acceleration, d.acceleration)
            d.any_velocity = d.any_velocity or add.any_velocity
            d.any_acceleration = d.any_acceleration or add.any_acceleration
            self.event(
                j,
                INFO,
                "disturbance_accepted",
                ev.vehicle,
                math.nan,
                f"{self.disturb_topic}: {intake.cut(yaml.safe_dump(ev.to_dict(), default_flow_style=True), 200)}",
            )
