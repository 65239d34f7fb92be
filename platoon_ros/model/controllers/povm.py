"""P-OVM, look to the leader (Hui & Zhang): a [V((x_N - x_i) / (N - i)) - v_i]."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Params
from platoon_ros.model.controllers.ovm import OVM, SENSITIVITY


class POVM(Controller):
    """The ring leader, whose leader is vehicle 1 (at x_1 + L, N - i = 1), follows it by OVM with a
    (the paper's Theorem 3.2): the default ring closure."""

    name = "povm"
    summary = "a [V((x_N - x_i) / (N - i)) - v_i]"
    source = "Hui & Zhang, A new platooning model for connected and autonomous vehicles to improve string stability"
    params = (SENSITIVITY,)
    inputs = (Input("leader", ("position",)),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        gap = obs.leader_gap()
        gap /= obs.vehicles_to_leader
        u = obs.V(gap)
        u -= obs.velocity
        u *= k["a"]
        return u

    def fallback(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """While the leader's broadcast is stale: OVM on the predecessor, same a."""
        return OVM(), {"a": k["a"]}
