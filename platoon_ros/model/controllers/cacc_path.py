"""The PATH CACC (Rajamani 2000; Rajamani's book eq. 7.39), as Plexe implements it: constant spacing,
with the predecessor's and the leader's velocity and commanded acceleration.

u_i = a1 u_{i+1} + a2 u_N + a3 (v_i - v_{i+1}) + a4 (v_i - v_N) + a5 (spacing - s),  s = x_{i+1} - x_i - l
a1 = 1 - c1, a2 = c1, a3 = -(2 xi - c1 (xi + sqrt(xi^2 - 1))) omega_n,
a4 = -(xi + sqrt(xi^2 - 1)) omega_n c1, a5 = -omega_n^2.
"""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.acc import ACC
from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.controllers.idm import gap


class CACCPath(Controller):
    """The ring leader has no leader ahead: it sees vehicle 1 (its predecessor, at x_1 + L) as its
    leader too (the default ring closure), so the predecessor fills both terms, as in T-OVM's closure."""

    name = "cacc_path"
    summary = (
        "(1 - c1) u_{i+1} + c1 u_N + a3 (v_i - v_{i+1}) + a4 (v_i - v_N) - omega_n^2 (spacing - s), "
        "a3 = -(2 xi - c1 (xi + sqrt(xi^2 - 1))) omega_n, a4 = -(xi + sqrt(xi^2 - 1)) omega_n c1"
    )
    source = (
        "Rajamani, Tan, Law, Zhang (2000), Demonstration of integrated longitudinal and lateral control "
        "for the operation of automated vehicles in platoons, IEEE TCST 8(4); as Plexe's MSCFModel_CC::_cacc"
    )
    params = (
        Param("spacing", 5.0, 0.0, unit="m", doc="desired gap (constant spacing)"),
        Param("c1", 0.5, 0.0, 1.0, unit="1", doc="weight of the leader's acceleration against the predecessor's"),
        Param("xi", 1.0, 1.0, unit="1", doc="damping ratio"),
        Param("omega_n", 0.2, 0.0, low_open=True, unit="rad/s", doc="bandwidth"),
    )
    inputs = (Input("predecessor", ("position", "velocity", "command")), Input("leader", ("velocity", "command")))
    fallback_when = ("predecessor", "leader")

    def acceleration(self, k: Params, obs: Observation) -> Any:
        c1, xi, wn = k["c1"], k["xi"], k["omega_n"]
        root = obs.ops.sqrt(xi * xi - 1.0)
        a3 = -(2.0 * xi - c1 * (xi + root)) * wn
        a4 = -(xi + root) * wn * c1
        a5 = -wn * wn
        v, pred, lead = obs.velocity, obs.predecessor, obs.leader
        epsilon = -gap(obs) + k["spacing"]
        return (
            (1.0 - c1) * pred.command
            + c1 * lead.command
            + a3 * (v - pred.velocity)
            + a4 * (v - lead.velocity)
            + a5 * epsilon
        )

    def fallback(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """While the predecessor's or the leader's broadcast is stale: ACC with its defaults (a time
        headway instead of the constant spacing), on the predecessor's held position and velocity."""
        return ACC(), ACC.defaults()
