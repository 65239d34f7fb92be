"""One vehicle's controller: its acceleration from its own state and the broadcasts it holds.

This is what a vehicle node runs each step. The in-process engine computes the same
laws on whole arrays (``platoon_ros.engine``); both end in ``model.control``. On one
vehicle's Python floats the laws run with V's ``scalar`` form (pure float arithmetic, the
same operations in the same order, so the same bits as numpy's path; about 1 us a command
instead of about 5 us).
"""

from __future__ import annotations

from collections.abc import Mapping

from platoon_ros.model import control, integrator
from platoon_ros.model.platoon import Platoon


def command(p: Platoon, vehicle_id: int, step: int, position: float, velocity: float,
            inputs: Mapping[int, float], model: str | None = None) -> float:
    """Acceleration of ``vehicle_id`` at ``step``; ``inputs`` maps sender id -> delivered position.

    ``model`` overrides the scenario's law (a follower degraded to "ovm", say).
    """
    model = model or p.model
    n = p.count
    if vehicle_id == n:
        if not p.ring:
            # The open-road leader tracks the prescribed sinusoid exactly.
            v_next = integrator.sinusoid_leader_velocity(step + 1, p.dt, p.leader["v0"], p.leader["amplitude"],
                                                         p.leader["period"])
            return float((v_next - velocity) / p.dt)
        ahead = inputs[1] + p.ring_length
        second = inputs[2] + p.ring_length if model == "fovm" else None
        return float(control.ring_leader_acceleration(model, p.V.scalar, p.a, p.b, position, velocity, ahead,
                                                      second))
    i = vehicle_id
    pred = inputs.get(i + 1)
    leader = inputs.get(n)
    second = None
    if model == "fovm":
        if i + 2 <= n:
            second = inputs[i + 2]
        elif p.ring:
            second = inputs[i + 2 - n] + p.ring_length
        else:
            second = 2.0 * pred - position  # open road: vehicle N-1 has one vehicle ahead
    return float(control.follower_acceleration(model, p.V.scalar, p.a, p.b, position, velocity, pred, leader,
                                               second, n - i))
