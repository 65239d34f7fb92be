"""ACC, constant time headway: k_s (s - s0 - h v_i) + k_v (v_{i+1} - v_i), s = x_{i+1} - x_i - l."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.controllers.idm import gap


class ACC(Controller):
    name = "acc"
    summary = "k_s (s - s0 - h v_i) + k_v (v_{i+1} - v_i), s = x_{i+1} - x_i - l"
    source = (
        "constant time headway ACC (Rajamani, Vehicle Dynamics and Control, 2nd ed. 2012, ch. 6; "
        "Plexe's _acc is k_v = 1/h, k_s = lambda/h, s0 = 2 m)"
    )
    params = (
        Param("h", 1.2, 0.0, unit="s", doc="time headway"),
        Param("s0", 2.0, 0.0, unit="m", doc="gap at standstill"),
        Param("k_s", 0.2, 0.0, unit="1/s^2", doc="gain on the spacing error"),
        Param("k_v", 0.7, 0.0, unit="1/s", doc="gain on the velocity difference"),
    )
    inputs = (Input("predecessor", ("position", "velocity")),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        v = obs.velocity
        error = gap(obs) - k["s0"] - k["h"] * v
        return k["k_s"] * error + k["k_v"] * (obs.predecessor.velocity - v)
