"""F-OVM, two vehicles ahead (Lenz, Wagner, Sollacher 1999):
a [V(x_{i+1} - x_i) - v_i] + b [V((x_{i+2} - x_i) / 2) - v_i]."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Params
from platoon_ros.model.controllers.ovm import TERM_SENSITIVITY
from platoon_ros.model.controllers.tovm import LEADER_SENSITIVITY

SECOND_SENSITIVITY = type(LEADER_SENSITIVITY)("b", 0.0, 0.0, unit="1/s", doc="sensitivity to the second vehicle ahead")


class FOVM(Controller):
    name = "fovm"
    summary = "a [V(x_{i+1} - x_i) - v_i] + b [V((x_{i+2} - x_i) / 2) - v_i]"
    source = "Lenz, Wagner, Sollacher (1999), Eur. Phys. J. B 7, 331"
    params = (TERM_SENSITIVITY, SECOND_SENSITIVITY)
    inputs = (Input("predecessor", ("position",)), Input("second_ahead", ("position",)))

    @classmethod
    def check(cls, k: Params) -> str | None:
        return None if k["a"] + k["b"] > 0 else f"a + b = {k['a'] + k['b']:g}: must be > 0"

    def acceleration(self, k: Params, obs: Observation) -> Any:
        v = obs.velocity
        u = obs.V(obs.headway())
        u -= v
        u *= k["a"]
        half = obs.second_gap()
        half *= 0.5
        w = obs.V(half)
        w -= v
        w *= k["b"]
        u += w
        return u

    def ring_closure(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """Its own law, with ring wrap (vehicles 1 and 2 at x + L)."""
        return self, dict(k)
