"""T-OVM, the leader plus the predecessor (Hui & Zhang):
a [V(x_{i+1} - x_i) - v_i] + b [V((x_N - x_i) / (N - i)) - v_i]."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.controllers.ovm import OVM, TERM_SENSITIVITY, TwoTermOVM

LEADER_SENSITIVITY = Param("b", 0.0, 0.0, unit="1/s", doc="sensitivity to the leader term")


class TOVM(TwoTermOVM):
    name = "tovm"
    summary = "a [V(x_{i+1} - x_i) - v_i] + b [V((x_N - x_i) / (N - i)) - v_i]"
    source = "Hui & Zhang, A new platooning model for connected and autonomous vehicles to improve string stability"
    params = (TERM_SENSITIVITY, LEADER_SENSITIVITY)
    inputs = (Input("predecessor", ("position",)), Input("leader", ("position",)))

    def far_gap(self, obs: Observation) -> Any:
        gap = obs.leader_gap()
        gap /= obs.vehicles_to_leader
        return gap

    def ring_closure(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """The ring leader follows vehicle 1 by OVM with a + b (the paper's Theorem 3.3): T-OVM
        with (a + b, 0), whose two terms then read the same vehicle."""
        return self, {"a": k["a"] + k["b"], "b": 0.0 * k["b"]}

    def fallback(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """While the leader's broadcast is stale: OVM on the predecessor with a."""
        return OVM(), {"a": k["a"]}
