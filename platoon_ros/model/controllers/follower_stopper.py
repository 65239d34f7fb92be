"""FollowerStopper (Stern et al. 2018, the controller that damped the ring-road wave), as FLOW's
FollowerStopper implements it: a commanded velocity from the gap, turned into an acceleration.

dv- = min(v_{i+1} - v_i, 0); dx_j = dx_j_0 + dv-^2 / (2 d_j), j = 1, 2, 3; w = min(max(v_{i+1}, 0), v_des)
v_cmd = 0 (s <= dx_1); w (s - dx_1) / (dx_2 - dx_1) (s <= dx_2); w + (v_des - v_i) (s - dx_2) / (dx_3 - dx_2)
(s <= dx_3); v_des (beyond); s = x_{i+1} - x_i - l. Command: clip((v_cmd - v_i) / dt, -decel, accel).
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.controllers.idm import gap


class FollowerStopper(Controller):
    name = "follower_stopper"
    summary = "clip((v_cmd(s, v_{i+1}, v_i) - v_i) / dt, -decel, accel), v_cmd piecewise in the gap s"
    source = (
        "Stern et al. (2018), Dissipation of stop-and-go waves via control of autonomous vehicles: field "
        "experiments, Transp. Res. C 89, 205; as FLOW's FollowerStopper "
        "(flow/controllers/velocity_controllers.py)"
    )
    params = (
        Param("v_des", 15.0, 0.0, unit="m/s", doc="desired velocity"),
        Param("dx_1_0", 4.5, 0.0, unit="m", doc="gap below which the command is 0 (at dv- = 0)"),
        Param("dx_2_0", 5.25, 0.0, unit="m", doc="end of the ramp to the predecessor's velocity (at dv- = 0)"),
        Param("dx_3_0", 6.0, 0.0, unit="m", doc="gap above which the command is v_des (at dv- = 0)"),
        Param("d_1", 1.5, 0.0, low_open=True, unit="m/s^2", doc="deceleration shaping dx_1"),
        Param("d_2", 1.0, 0.0, low_open=True, unit="m/s^2", doc="deceleration shaping dx_2"),
        Param("d_3", 0.5, 0.0, low_open=True, unit="m/s^2", doc="deceleration shaping dx_3"),
        Param("accel", 2.6, 0.0, low_open=True, unit="m/s^2", doc="largest command (FLOW's max_accel)"),
        Param("decel", 4.5, 0.0, low_open=True, unit="m/s^2", doc="largest braking command (FLOW's max_deaccel)"),
    )
    inputs = (Input("predecessor", ("position", "velocity")),)

    @classmethod
    def check(cls, k: Params) -> str | None:
        """The windows must nest, dx_1 <= dx_2 <= dx_3, at every closing speed."""
        if not k["dx_1_0"] <= k["dx_2_0"] <= k["dx_3_0"]:
            return f"dx_1_0, dx_2_0, dx_3_0 = {k['dx_1_0']:g}, {k['dx_2_0']:g}, {k['dx_3_0']:g}: must not decrease"
        if not k["d_1"] >= k["d_2"] >= k["d_3"]:
            return f"d_1, d_2, d_3 = {k['d_1']:g}, {k['d_2']:g}, {k['d_3']:g}: must not increase"
        return None

    def acceleration(self, k: Params, obs: Observation) -> Any:
        ops, v, lead = obs.ops, obs.velocity, obs.predecessor.velocity
        dx = gap(obs)
        dv_minus = ops.minimum(lead - v, 0.0)
        square = dv_minus * dv_minus
        dx_1 = k["dx_1_0"] + 1.0 / (2.0 * k["d_1"]) * square
        dx_2 = k["dx_2_0"] + 1.0 / (2.0 * k["d_2"]) * square
        dx_3 = k["dx_3_0"] + 1.0 / (2.0 * k["d_3"]) * square
        w = ops.minimum(ops.maximum(lead, 0.0), k["v_des"])
        # an empty window (equal bounds) is never taken; the guard only avoids dividing by zero in it
        w12, w23 = dx_2 - dx_1, dx_3 - dx_2
        w12, w23 = ops.where(w12 > 0.0, w12, 1.0), ops.where(w23 > 0.0, w23, 1.0)
        v_cmd = ops.where(
            dx <= dx_1,
            0.0,
            ops.where(
                dx <= dx_2,
                w * (dx - dx_1) / w12,
                ops.where(dx <= dx_3, w + (k["v_des"] - v) * (dx - dx_2) / w23, k["v_des"]),
            ),
        )
        u = (v_cmd - v) / obs.dt
        return ops.minimum(ops.maximum(u, -k["decel"]), k["accel"])
