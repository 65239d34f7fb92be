"""CACC after Ploeg et al. (2011), as Plexe discretises it: constant time headway spacing with the
predecessor's commanded acceleration fed forward over the link.

u_i(k) = u_i(k-1) + (1/h) (-u_i(k-1) + kp (s - (2 + h v_i)) + kd (v_{i+1} - v_i - h a_i) + u_{i+1}) dt

s = x_{i+1} - x_i - l, a_i the vehicle's own applied acceleration of the step before, u_{i+1} the
predecessor's delivered command, u_i(k-1) the controller's memory ``u`` (0 at step 0).
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.acc import ACC
from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.controllers.idm import gap

STANDSTILL = 2.0  # m: the gap at standstill, fixed in Plexe's _ploeg


class CACCPloeg(Controller):
    name = "cacc_ploeg"
    summary = "u_i += (1/h) (-u_i + kp (s - (2 + h v_i)) + kd (v_{i+1} - v_i - h a_i) + u_{i+1}) dt"
    source = (
        "Ploeg, Scheepers, van Nunen, van de Wouw, Nijmeijer (2011), Design and experimental evaluation "
        "of cooperative adaptive cruise control, IEEE ITSC; as Plexe's MSCFModel_CC::_ploeg"
    )
    params = (
        Param("h", 0.5, 0.0, low_open=True, unit="s", doc="time headway"),
        Param("kp", 0.2, 0.0, unit="1/s^2", doc="gain on the spacing error"),
        Param("kd", 0.7, 0.0, unit="1/s", doc="gain on the error's derivative"),
    )
    inputs = (Input("predecessor", ("position", "velocity", "command")),)
    memory = ("u",)
    fallback_when = ("predecessor",)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        u = obs.memory.get("u", 0.0)
        h, v = k["h"], obs.velocity
        # Plexe's order of operations, term by term
        term = (
            -u
            + k["kp"] * (gap(obs) - (STANDSTILL + h * v))
            + k["kd"] * (obs.predecessor.velocity - v - h * obs.acceleration)
            + obs.predecessor.command
        )
        new = u + (1.0 / h * term) * obs.dt
        return new, {"u": new}

    def fallback(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """While the predecessor's broadcast is stale: ACC with the same headway and gains (h, s0 = 2 m,
        k_s = kp, k_v = kd), on the held position and velocity, without the command fed forward."""
        return ACC(), {"h": k["h"], "s0": STANDSTILL, "k_s": k["kp"], "k_v": k["kd"]}
