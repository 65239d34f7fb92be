"""The scenario's disturbance timeline, as per-step override tables.

``set_velocity`` at time t sets the vehicle's velocity at step round(t / dt), before
any command for that step is computed. ``acceleration`` with ``duration`` replaces the
vehicle's applied acceleration for steps round(t / dt) .. round((t + duration) / dt) - 1
(brake the leader at -3 m/s^2 for 2 s, say). NaN means "no override".
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np

from platoon_ros.model.spec import Disturbance


class DisturbancePlan:
    def __init__(self, disturbances: Iterable[Disturbance], count: int, steps: int, dt: float):
        self.velocity = np.full((steps + 1, count), np.nan)
        self.acceleration = np.full((steps + 1, count), np.nan)
        for ev in disturbances:
            k = ev.vehicle - 1
            start = int(round(ev.time / dt))
            if ev.set_velocity is not None:
                if start <= steps:
                    self.velocity[start, k] = ev.set_velocity
            elif ev.acceleration is not None and ev.duration is not None:
                end = min(int(round((ev.time + ev.duration) / dt)), steps + 1)
                self.acceleration[start:end, k] = ev.acceleration
        self.any_velocity = bool(np.isfinite(self.velocity).any())
        self.any_acceleration = bool(np.isfinite(self.acceleration).any())

    def events_at(self, j: int) -> list[tuple[int, str, float]]:
        """(vehicle_id, kind, value) of the disturbances that start at step j."""
        out = []
        for k in np.flatnonzero(np.isfinite(self.velocity[j])):
            out.append((int(k) + 1, "set_velocity", float(self.velocity[j, k])))
        for k in np.flatnonzero(np.isfinite(self.acceleration[j])):
            if j == 0 or not np.isfinite(self.acceleration[j - 1, k]):
                out.append((int(k) + 1, "acceleration", float(self.acceleration[j, k])))
        return out
