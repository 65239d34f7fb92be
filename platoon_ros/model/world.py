"""What the world does each step, shared by the in-process engine and the world node.

Order at step j: (1) ``set_velocity`` disturbances overwrite v_j, (2) vehicles compute
their commands from what they see at slot j, (3) ``apply_overrides`` replaces commands
under an acceleration disturbance, (4) ``advance`` integrates to step j + 1, with the
open-road leader's velocity set exactly to the sinusoid.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.model import integrator
from platoon_ros.model.disturbances import DisturbancePlan
from platoon_ros.model.platoon import Platoon


def leader_profile(p: Platoon) -> np.ndarray | None:
    """The open-road leader's velocity at steps 0..steps + 1 (None on the ring)."""
    if p.ring:
        return None
    ld = p.leader
    assert ld.v0 is not None and ld.amplitude is not None and ld.period is not None  # validated: a sinusoid
    profile: np.ndarray = integrator.sinusoid_leader_velocity(
        np.arange(p.steps + 2), p.dt, ld.v0, ld.amplitude, ld.period
    )
    return profile


def override_velocity(dist: DisturbancePlan, j: int, velocity: np.ndarray) -> None:
    """In place: v_j of vehicles with a set_velocity disturbance at step j (last axis = vehicle)."""
    if dist.any_velocity:
        override = dist.velocity[j]
        mask = np.isfinite(override)
        if mask.any():
            velocity[..., mask] = override[mask]


def apply_overrides(dist: DisturbancePlan, j: int, acceleration: np.ndarray) -> None:
    """In place: the commanded accelerations replaced where an acceleration disturbance is active."""
    if dist.any_acceleration:
        override = dist.acceleration[j]
        mask = np.isfinite(override)
        if mask.any():
            acceleration[..., mask] = override[mask]


def advance(
    p: Platoon, dist: DisturbancePlan, j: int, position: Any, velocity: Any, acceleration: Any, profile: Any
) -> tuple[Any, Any]:
    """(x_{j+1}, v_{j+1}) from the applied accelerations at step j."""
    x_next, v_next = integrator.step(position, velocity, acceleration, p.dt)
    if profile is not None and not np.isfinite(dist.acceleration[j, -1]):
        # the prescribed velocity exactly, not v + ((v' - v) / dt) dt with its round-off
        v_next[..., -1] = profile[j + 1]
        x_next[..., -1] = position[..., -1] + 0.5 * (velocity[..., -1] + profile[j + 1]) * p.dt
    return x_next, v_next
