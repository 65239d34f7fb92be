"""OVM, the optimal velocity model (Bando et al. 1995): a [V(x_{i+1} - x_i) - v_i]."""

from __future__ import annotations

from typing import Any

from platoon_ros.model.controllers.base import Controller, Input, Observation, Param, Params

SENSITIVITY = Param("a", 0.8, 0.0, unit="1/s", doc="sensitivity: how fast the speed follows V(headway)", low_open=True)
# in a two-term law one sensitivity may be 0, as long as a + b > 0
TERM_SENSITIVITY = Param("a", 0.8, 0.0, unit="1/s", doc="sensitivity to the predecessor term")


class OVM(Controller):
    name = "ovm"
    summary = "a [V(x_{i+1} - x_i) - v_i]"
    source = "Bando, Hasebe, Nakayama, Shibata, Sugiyama (1995), Phys. Rev. E 51, 1035"
    params = (SENSITIVITY,)
    inputs = (Input("predecessor", ("position",)),)

    def acceleration(self, k: Params, obs: Observation) -> Any:
        u = obs.V(obs.headway())
        u -= obs.velocity
        u *= k["a"]
        return u


class TwoTermOVM(Controller):
    """a [V(x_{i+1} - x_i) - v_i] + b [V(g_i) - v_i], one subclass per far gap g_i (T-OVM, F-OVM)."""

    @classmethod
    def check(cls, k: Params) -> str | None:
        return None if k["a"] + k["b"] > 0 else f"a + b = {k['a'] + k['b']:g}: must be > 0"

    def far_gap(self, obs: Observation) -> Any:
        """g_i, a fresh value (``V`` may consume it)."""
        raise NotImplementedError

    def acceleration(self, k: Params, obs: Observation) -> Any:
        v = obs.velocity
        u = obs.V(obs.headway())
        u -= v
        u *= k["a"]
        w = obs.V(self.far_gap(obs))
        w -= v
        w *= k["b"]
        u += w
        return u
