"""One vehicle's command from its own state and the broadcasts it holds: a batch of one.

This is what a vehicle node runs each step. It evaluates the very controller the in-process
engine evaluates over arrays (``model.fleet``), on Python floats with V's ``scalar`` form (pure
float arithmetic, the same operations in the same order, so the same bits as numpy's path;
about 1 us a command instead of about 5 us).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from platoon_ros.model import controllers, integrator
from platoon_ros.model.controllers.base import Controller, Neighbour, Observation
from platoon_ros.model.platoon import Platoon


class _FloatOps:
    maximum = staticmethod(max)
    minimum = staticmethod(min)
    sqrt = staticmethod(math.sqrt)
    exp = staticmethod(math.exp)

    @staticmethod
    def where(c: Any, a: Any, b: Any) -> Any:
        return a if c else b

    @staticmethod
    def power(a: Any, b: Any) -> Any:
        # numpy's (SIMD) pow, not math.pow: they differ in the last bit for about one value in twenty
        return float(np.power(a, b))


FLOAT_OPS = _FloatOps()


def params_of(p: Platoon, law: Controller) -> dict[str, float]:
    """The scenario's parameters that ``law`` declares."""
    given = {"a": p.a, "b": p.b}
    return {prm.name: given.get(prm.name, prm.default) for prm in law.params}


def law_of(p: Platoon, vehicle_id: int, model: str | None = None) -> tuple[Controller, dict[str, float]]:
    """The controller (and parameters) vehicle ``vehicle_id`` runs: the scenario's, its fallback when
    ``model`` names another law (a degraded follower), or the ring closure for the ring leader."""
    law = controllers.get(p.model)
    k: dict[str, Any] = params_of(p, law)
    if vehicle_id == p.count and p.ring:
        return law.ring_closure(k)
    if model is not None and model != p.model:
        fallback = law.fallback(k)
        if fallback is not None and fallback[0].name == model:
            return fallback
        other = controllers.get(model)
        return other, params_of(p, other)
    return law, k


def command(p: Platoon, vehicle_id: int, step: int, position: float, velocity: float,
            inputs: Mapping[int, float], model: str | None = None) -> float:
    """Acceleration of ``vehicle_id`` at ``step``; ``inputs`` maps sender id -> delivered position.

    ``model`` names the law to run when it is not the scenario's (a follower degraded to its
    controller's fallback, "ovm" for P-OVM and T-OVM).
    """
    n = p.count
    if vehicle_id == n and not p.ring:
        # The open-road leader tracks the prescribed sinusoid exactly.
        v_next = integrator.sinusoid_leader_velocity(step + 1, p.dt, p.leader["v0"], p.leader["amplitude"],
                                                     p.leader["period"])
        return float((v_next - velocity) / p.dt)
    law, k = law_of(p, vehicle_id, model)
    obs = Observation(position=position, velocity=velocity, vehicles_to_leader=n - vehicle_id, V=p.V.scalar,
                      ops=FLOAT_OPS, dt=p.dt, vehicle_length=p.vehicle_length)
    for inp in law.inputs:
        setattr(obs, inp.source, Neighbour(position=_neighbour_position(p, vehicle_id, inp.source, position,
                                                                        inputs)))
    return float(law.acceleration(k, obs))


def _neighbour_position(p: Platoon, i: int, source: str, position: float, inputs: Mapping[int, float]) -> float:
    n = p.count
    if source == "leader":
        return inputs[n]
    ahead = i + 1 if source == "predecessor" else i + 2
    if ahead <= n:
        return inputs[ahead]
    if p.ring:
        return inputs[ahead - n] + p.ring_length
    return 2.0 * inputs[n] - position  # open road: vehicle N-1 has one vehicle ahead
