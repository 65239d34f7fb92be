"""The world side: the acceleration of a vehicle that does not answer its step (the timeout policy)."""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.errors import InputError


def timeout_acceleration(policy: str, previous_acceleration: Any, velocity: Any, deceleration: float, dt: float) -> Any:
    """The acceleration the world applies to a vehicle whose command did not come in time.

    'hold': the acceleration applied at the previous step (0 before the first step).
    'brake': -deceleration, but never past a stop: no less than -velocity / dt, and 0 at rest.
    Works elementwise on numpy arrays and on floats.
    """
    if policy == "hold":
        return np.zeros_like(velocity) + (0.0 if previous_acceleration is None else previous_acceleration)
    if policy == "brake":
        return np.minimum(0.0, np.maximum(-deceleration, -np.asarray(velocity, dtype=float) / dt))
    raise InputError(f"unknown timeout policy {policy!r}")
