"""F-OVM, two vehicles ahead (Lenz, Wagner, Sollacher 1999):
a [V(x_{i+1} - x_i) - v_i] + b [V((x_{i+2} - x_i) / 2) - v_i]."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params
from platoon_ros.model.controllers.ovm import TERM_SENSITIVITY, TwoTermOVM

SECOND_SENSITIVITY = Param("b", 0.0, 0.0, unit="1/s", doc="sensitivity to the second vehicle ahead")


class FOVM(TwoTermOVM):
    name = "fovm"
    summary = "a [V(x_{i+1} - x_i) - v_i] + b [V((x_{i+2} - x_i) / 2) - v_i]"
    source = "Lenz, Wagner, Sollacher (1999), Eur. Phys. J. B 7, 331"
    params = (TERM_SENSITIVITY, SECOND_SENSITIVITY)
    inputs = (Input("predecessor", ("position",)), Input("second_ahead", ("position",)))

    def far_gap(self, obs: Observation) -> Any:
        half = obs.second_gap()
        half *= 0.5
        return half

    def ring_closure(self, k: Params) -> tuple[Controller, dict[str, Any]]:
        """Its own law, with ring wrap (vehicles 1 and 2 at x + L)."""
        return self, dict(k)
