"""FVDM, the full velocity difference model (Jiang, Wu, Zhu 2001, Phys. Rev. E 64, 017101):

    dv_i/dt = kappa [V(x_{i+1} - x_i) - v_i] + lambda (v_{i+1} - v_i)

OVM plus a term in the velocity difference to the predecessor, which removes OVM's unrealistic
accelerations and improves its stability: the uniform flow is linearly stable when
kappa + 2 lambda > 2 V'(h) (their eq. 7, in this notation).
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params


class FVDM(Controller):
    name = "fvdm"
    summary = "kappa [V(x_{i+1} - x_i) - v_i] + lambda (v_{i+1} - v_i)"
    source = "Jiang, Wu, Zhu (2001), Full velocity difference model, Phys. Rev. E 64, 017101"
    params = (
        Param("kappa", 0.41, 0.0, unit="1/s", doc="sensitivity to the optimal velocity"),
        Param("lambda", 0.5, 0.0, unit="1/s", doc="sensitivity to the velocity difference v_{i+1} - v_i"),
    )
    inputs = (Input("predecessor", ("position", "velocity")),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        ahead = obs.predecessor
        u = obs.V(ahead.position - obs.position)
        u -= obs.velocity
        u *= k["kappa"]
        dv = ahead.velocity - obs.velocity
        dv *= k["lambda"]
        u += dv
        return u
