"""IDM, the Intelligent Driver Model (Treiber, Hennecke, Helbing 2000):
a_max [1 - (v_i / v0)^delta - (s* / s)^2], s* = s0 + max(0, v_i T + v_i (v_i - v_{i+1}) / (2 sqrt(a_max decel))),
and never below -v_i / dt (the vehicle stops within the step instead of reversing)."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params

# FLOW's guard against a zero gap: a gap within 1 mm of zero counts as 1 mm.
GAP_FLOOR = 1e-3


def gap(obs: Observation) -> Any:
    """The bumper-to-bumper gap to the predecessor: x_{i+1} - x_i - l (a fresh value)."""
    s = obs.headway()
    s -= obs.vehicle_length
    return s


class IDM(Controller):
    name = "idm"
    summary = (
        "a_max [1 - (v_i/v0)^delta - (s*/s)^2], "
        "s* = s0 + max(0, v_i T + v_i (v_i - v_{i+1}) / (2 sqrt(a_max decel))); >= -v_i/dt"
    )
    source = (
        "Treiber, Hennecke, Helbing (2000), Phys. Rev. E 62, 1805; as FLOW's IDMController "
        "(flow/controllers/car_following_models.py)"
    )
    params = (
        Param("v0", 30.0, 0.0, low_open=True, unit="m/s", doc="desired velocity"),
        Param("T", 1.5, 0.0, unit="s", doc="safe time headway"),
        Param("s0", 2.0, 0.0, unit="m", doc="jam distance (minimum gap at standstill)"),
        Param("a_max", 1.0, 0.0, low_open=True, unit="m/s^2", doc="maximum acceleration"),
        Param("decel", 1.5, 0.0, low_open=True, unit="m/s^2", doc="comfortable deceleration"),
        Param("delta", 4.0, 0.0, low_open=True, unit="1", doc="acceleration exponent"),
    )
    inputs = (Input("predecessor", ("position", "velocity")),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        ops, v = obs.ops, obs.velocity
        s = gap(obs)
        s = ops.where(s > -GAP_FLOOR, ops.maximum(s, GAP_FLOOR), s)
        dynamic = v * k["T"] + v * (v - obs.predecessor.velocity) / (2.0 * ops.sqrt(k["a_max"] * k["decel"]))
        s_star = k["s0"] + ops.maximum(dynamic, 0.0)
        # max(v, 0): the IDM is defined for v >= 0 (forward Euler may step below) and the power stays real
        free = ops.power(ops.maximum(v, 0.0) / k["v0"], k["delta"])
        r = s_star / s
        u = k["a_max"] * (1.0 - free - r * r)
        # stop, never reverse, within the step (speeds in SUMO and FLOW never go below 0)
        return ops.maximum(u, -v / obs.dt)
