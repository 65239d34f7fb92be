"""Linear stability of any platoon: each vehicle its own controller, parameters and actuator lag,
with the channel's delay per link; laws with memory and laws reading a broadcast command included.

``analyse_platoon`` takes the vehicles' laws; ``analyse_scenario`` a resolved scenario (mixed or
not, ``vehicles.overrides`` and ``dynamics`` read as the engine reads them). Both give a
:class:`PlatoonAnalysis`: the continuous-time roots (exact delays), the spectral radius of the
engine's exact one-step map (lag and delay lines included) and, on the open road, the peaks of
|Gamma(i omega)| in both time bases. The method: ``model.linear_platoon`` (equilibrium, Jacobian)
and ``model.linear_systems`` (the systems); docs/design/linear-stability.md.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model import controllers, schedule
from platoon_ros.model import linear_modes as lmod
from platoon_ros.model import linear_systems as sy
from platoon_ros.model.controllers.base import Controller
from platoon_ros.model.linear_equilibrium import link_delays
from platoon_ros.model.linear_platoon import (
    MixedEquilibrium,
    MixedJacobian,
    MixedPlatoon,
    jacobian,
    open_equilibrium,
)
from platoon_ros.model.linear_ring import ring_equilibrium
from platoon_ros.model.linear_string import StringStability, default_omega, peaks, ratios
from platoon_ros.model.optimal_velocity import make_optimal_velocity
from platoon_ros.model.spec import Scenario

NEUTRAL = 1e-9
UNDEFINED = "not defined"  # the continuous verdict of an algebraic loop (linear_systems.LOOP says why)
KINK = "undetermined"  # on a kink whose two one-sided linearisations disagree


def verdict(growth: float) -> str:
    if math.isnan(growth):
        return UNDEFINED
    return "stable" if growth < -NEUTRAL else "unstable" if growth > NEUTRAL else "neutral"


def _growth(rho: float, dt: float) -> float:
    return math.log(rho) / dt if rho > 0 else -math.inf


@dataclass(frozen=True)
class PlatoonAnalysis:
    """Everything ``analyse_platoon`` finds; growth rates in 1/s, the spectral radius per step."""

    platoon: MixedPlatoon
    equilibrium: MixedEquilibrium
    jacobian: MixedJacobian
    tau: np.ndarray  # per sender (s)
    delay_steps: np.ndarray  # per sender, round(tau / dt)
    continuous: sy.Continuous
    discrete: sy.Discrete
    roots: sy.Roots
    max_real: float
    verdict: str
    spectral_radius: float
    discrete_growth: float
    discrete_verdict: str
    zero_mode_deflated: bool
    string: dict[str, StringStability] | None
    discrete_eigenvalues: np.ndarray | None = None  # of the one-step map (translation and family out on the ring)
    modes: lmod.RingModes | None = None  # the ring: family of equilibria, the rest, what the headways see
    sides: dict[str, dict[str, Any]] | None = None  # on a kink: the right and left linearisations' verdicts

    @property
    def family_dimension(self) -> int:
        return 0 if self.modes is None else self.modes.family.dimension

    @property
    def headway_growth(self) -> float:
        """ln(rho) / dt of the part of the one-step map the headways observe (the whole map off the ring)."""
        return self.discrete_growth if self.modes is None else _growth(self.modes.headway_radius, self.platoon.dt)

    @property
    def headway_verdict(self) -> str:
        v = verdict(self.headway_growth)
        if self.sides and len({side["headway_verdict"] for side in self.sides.values()}) > 1:
            return KINK
        return v

    def response(self, omega: Any, discrete: bool) -> np.ndarray:
        """Open road: complex positions (W, N) per unit leader velocity amplitude at ``omega`` (rad/s)."""
        if self.platoon.ring:
            raise InputError("frequency responses are for the open road (the leader is the input)")
        w = np.atleast_1d(np.asarray(omega, dtype=float))
        if discrete:
            return sy.response_discrete(self.discrete, w, self.platoon.dt, int(self.delay_steps[-1]))
        return sy.response_continuous(self.continuous, w)

    def gamma(self, omega: Any, discrete: bool) -> dict[str, np.ndarray]:
        """|Gamma(i omega)| curves: 'predecessor' and 'leader' (W, N-1), 'head_to_tail' (W,)."""
        return ratios(self.response(omega, discrete))

    def discrete_growth_radius_headway(self) -> float:
        return self.spectral_radius if self.modes is None else self.modes.headway_radius

    def as_dict(self) -> dict[str, Any]:
        pl, eq = self.platoon, self.equilibrium
        laws = [{"law": m.law.name, "params": dict(m.k), "lag_tau": m.lag} for m in pl.members]
        if not pl.ring:
            laws[-1] = {"law": None, "params": {}, "lag_tau": 0.0}  # prescribed
        return {
            "vehicles": laws,
            "mixed": pl.mixed,
            "count": pl.n,
            "ring": pl.ring,
            "dt": pl.dt,
            "equilibrium": {
                "velocity": eq.velocity,
                "headway": [None if math.isnan(h) else float(h) for h in eq.headway],
                "memory": {f"{i + 1}.{name}": float(v) for (i, name), v in zip(pl.memory, eq.memory)},
                "residual": eq.residual,
            },
            "delay": {
                "leader": float(self.tau[-1]),
                "predecessor": float(self.tau[0]),
                "leader_steps": int(self.delay_steps[-1]),
                "predecessor_steps": int(self.delay_steps[0]),
            },
            "continuous": {
                "max_real": None if math.isnan(self.max_real) else self.max_real,
                "verdict": self.verdict,
                "rightmost": [[float(z.real), float(z.imag)] for z in self.roots.roots[:6]],
                "method": self.roots.method,
                "refined": self.roots.refined,
            },
            "discrete": {
                "spectral_radius": self.spectral_radius,
                "growth": self.discrete_growth,
                "verdict": self.discrete_verdict,
                "state_dimension": int(self.discrete.P.shape[0]),
            },
            "zero_mode_deflated": self.zero_mode_deflated,
            "family": None
            if self.modes is None
            else {
                "dimension": self.family_dimension,
                "rejected": self.modes.family.rejected,
                "note": "equilibria next to this one (besides the translation), eigenvalue 1 each, "
                "not part of the verdict: a perturbation along them lands on another equilibrium",
            },
            "headways": {
                "spectral_radius": self.discrete_growth_radius_headway(),
                "growth": self.headway_growth,
                "verdict": self.headway_verdict,
            },
            # vehicles whose law is not differentiable at the equilibrium: the numbers are for the
            # average of its one-sided slopes; ``sides`` has each side's verdicts
            "kinks": [i + 1 for i in self.jacobian.kinks],
            "sides": self.sides,
            "string": None if self.string is None else {k: v.as_dict() for k, v in self.string.items()},
            # on a kink whose sides disagree on string stability there is no string verdict
            "string_verdict": self.string_verdict,
        }

    @property
    def string_verdict(self) -> str | None:
        """'string stable' / 'string unstable' (discrete time), 'undetermined' on a kink whose sides
        disagree; None on the ring."""
        if self.string is None:
            return None
        if self.sides and len({side.get("string_stable") for side in self.sides.values()}) > 1:
            return KINK
        return "string stable" if self.string["discrete"].stable else "string unstable"


def analyse_platoon(
    laws: Sequence[tuple[Controller, Mapping[str, Any]]],
    V: Any,
    ring_length: float | None,
    dt: float,
    delay: Mapping[str, float] | None = None,
    lags: Sequence[float] | None = None,
    *,
    leader_velocity: float | None = None,
    vehicle_length: float = 5.0,
    omega: Any = None,
    string: bool = True,
) -> PlatoonAnalysis:
    """Linear stability of N = len(laws) vehicles, vehicle i + 1 running ``laws[i]`` (the ring
    leader its law's ``ring_closure``; the open-road leader's entry is ignored: it is prescribed).

    ``delay``: seconds per link {"leader": s, "predecessor": s} (whole steps round(s / dt) in
    discrete time); ``lags``: each vehicle's actuator lag tau (s). Bad arguments raise InputError;
    no equilibrium, EquilibriumError.
    """
    pl = MixedPlatoon(laws, V, ring_length, dt, lags, vehicle_length)
    tau = link_delays(pl.n, delay)
    if pl.ring:
        eq = ring_equilibrium(pl, tau)
    else:
        if leader_velocity is None:
            raise InputError("open road: leader_velocity (the leader's cruising speed v0) is required")
        eq = open_equilibrium(pl, leader_velocity, tau)
    J = jacobian(pl, eq, tau)
    steps = np.rint(tau / pl.dt).astype(int)
    family = lmod.equilibrium_family(pl, eq, tau) if pl.ring else None
    cont, roots, deflated, disc, dev, rho, modes = _systems(pl, J, tau, steps, family)
    sides = None
    if J.kinks:  # not differentiable there: each one-sided linearisation, the verdict only if they agree
        sides = {}
        for name, sign in (("right", 1), ("left", -1)):
            out = _systems(pl, jacobian(pl, eq, tau, side=sign), tau, steps, family)
            hr = out[5] if out[6] is None else out[6].headway_radius
            sides[name] = {
                "continuous_max_real": out[1].max_real,
                "continuous_verdict": verdict(out[1].max_real),
                "spectral_radius": out[5],
                "discrete_verdict": verdict(_growth(out[5], pl.dt)),
                "headway_verdict": verdict(_growth(hr, pl.dt)),
            }
            if not pl.ring and string:  # the string verdict of this side (discrete time)
                d = out[3]
                wd = default_omega(pl.dt, True) if omega is None else np.asarray(omega, dtype=float)
                pk = peaks(
                    functools.partial(sy.response_discrete, d, dt=pl.dt, leader_steps=int(steps[-1])), wd, "discrete"
                )
                sides[name]["string_head_to_tail"] = pk.head_to_tail.value
                sides[name]["string_stable"] = pk.stable
    growth = _growth(rho, pl.dt)
    strings = None
    if not pl.ring and string:
        wc = default_omega(pl.dt, False) if omega is None else np.asarray(omega, dtype=float)
        wd = default_omega(pl.dt, True) if omega is None else np.asarray(omega, dtype=float)
        strings = {
            "continuous": peaks(lambda w: sy.response_continuous(cont, w), wc, "continuous"),
            "discrete": peaks(lambda w: sy.response_discrete(disc, w, pl.dt, int(steps[-1])), wd, "discrete"),
        }

    def agreed(key: str, value: str) -> str:
        return KINK if sides and len({s[key] for s in sides.values()}) > 1 else value

    return PlatoonAnalysis(
        pl,
        eq,
        J,
        tau,
        steps,
        cont,
        disc,
        roots,
        roots.max_real,
        agreed("continuous_verdict", verdict(roots.max_real)),
        rho,
        growth,
        agreed("discrete_verdict", verdict(growth)),
        deflated,
        strings,
        dev,
        modes,
        sides,
    )


def _systems(
    pl: MixedPlatoon, J: MixedJacobian, tau: np.ndarray, steps: np.ndarray, family: lmod.Family | None
) -> tuple[sy.Continuous, sy.Roots, bool, sy.Discrete, np.ndarray, float, lmod.RingModes | None]:
    """Both time bases of one Jacobian: (continuous system, its roots, deflated, the one-step map,
    its eigenvalues and spectral radius without the translation and the family, the ring's modes)."""
    cont = sy.continuous(pl, J, tau)
    fam_c = None if family is None else sy.continuous_directions(pl, family.directions)
    roots, deflated = sy.continuous_roots(cont, pl.ring, family=fam_c)
    disc = sy.one_step(pl, J, steps)
    if family is None:
        dev, rho = lmod.spectral_radius(disc.P)
        return cont, roots, deflated, disc, dev, rho, None
    states = lmod.discrete_directions(family, pl.dynamic.size, len(pl.memory), disc.P.shape[0], disc.lines, pl.dt)
    modes = lmod.ring_modes(disc.P, disc.mode, states, family, pl.n)
    return cont, roots, deflated and modes.deflated, disc, modes.eigenvalues, modes.spectral_radius, modes


def scenario_laws(s: Scenario) -> tuple[list[tuple[Controller, dict[str, Any]]], list[float]]:
    """Each vehicle's (controller, parameters) and actuator lag from a resolved scenario, as the
    engine reads ``model``, ``vehicles.overrides`` and ``dynamics``."""
    n = s.vehicles.count
    laws = [(controllers.get(s.model.type), dict(s.model.params))] * n
    lags = [float(s.dynamics.tau)] * n
    for o in s.vehicles.overrides:
        for vid in o.ids:
            laws[vid - 1] = (controllers.get(o.model.type), dict(o.model.params))
            lags[vid - 1] = float(o.dynamics.tau)
    if not s.road.ring:
        lags[-1] = 0.0  # the prescribed leader has no actuator
    return laws, lags


def analyse_scenario(s: Scenario, *, omega: Any = None, string: bool = True) -> PlatoonAnalysis:
    """``analyse_platoon`` for a resolved scenario (``scenario.load_scenario``'s, or a bag's): its
    laws, lags, V, road, dt, vehicle length and link delays; jitter, loss and the actuator's clip
    are not part of the linear analysis. With controller switches: the configuration after the last."""
    s = schedule.after_last_switch(s)
    laws, lags = scenario_laws(s)
    V = make_optimal_velocity(s.optimal_velocity, s.vehicles.length)
    delay = {"leader": float(s.network.leader.delay), "predecessor": float(s.network.predecessor.delay)}
    return analyse_platoon(
        laws,
        V,
        s.road.length if s.road.ring else None,
        s.simulation.dt,
        delay,
        lags,
        leader_velocity=None if s.road.ring else s.leader.v0,
        vehicle_length=s.vehicles.length,
        omega=omega,
        string=string,
    )


__all__ = ["PlatoonAnalysis", "analyse_platoon", "analyse_scenario", "scenario_laws", "verdict"]
