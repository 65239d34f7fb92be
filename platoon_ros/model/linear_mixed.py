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

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model import controllers, schedule
from platoon_ros.model import linear_systems as sy
from platoon_ros.model.controllers.base import Controller
from platoon_ros.model.linear_equilibrium import link_delays
from platoon_ros.model.linear_platoon import (
    MixedEquilibrium,
    MixedJacobian,
    MixedPlatoon,
    jacobian,
    open_equilibrium,
    ring_equilibrium,
)
from platoon_ros.model.linear_string import Peak, StringStability, default_omega, ratios
from platoon_ros.model.optimal_velocity import make_optimal_velocity
from platoon_ros.model.spec import Scenario

NEUTRAL = 1e-9


def verdict(growth: float) -> str:
    return "stable" if growth < -NEUTRAL else "unstable" if growth > NEUTRAL else "neutral"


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
    discrete_eigenvalues: np.ndarray | None = None  # of the one-step map (zero mode out on the ring)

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
                "max_real": self.max_real,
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
            # vehicles whose law is not differentiable at the equilibrium: the numbers are for the
            # average of its one-sided slopes (follower_stopper sits on the kink s = dx_2)
            "kinks": [i + 1 for i in self.jacobian.kinks],
            "string": None if self.string is None else {k: v.as_dict() for k, v in self.string.items()},
        }


def _peak(response: Any, omega: np.ndarray, key: str, values: np.ndarray) -> Peak:
    """The grid maximum, refined by zooming (3 times, 64 points) between its grid neighbours."""
    col = values if values.ndim == 2 else values[:, None]
    j, c = (int(i) for i in np.unravel_index(int(np.nanargmax(col)), col.shape))
    best, where = float(col[j, c]), float(omega[j])
    lo, hi = float(omega[max(j - 1, 0)]), float(omega[min(j + 1, omega.size - 1)])
    for _ in range(3):
        if not hi > lo:
            break
        grid = np.linspace(lo, hi, 64)
        r = ratios(response(grid))[key]
        r = r if r.ndim == 2 else r[:, None]
        k = int(np.nanargmax(r[:, c]))
        if r[k, c] > best:
            best, where = float(r[k, c]), float(grid[k])
        lo, hi = float(grid[max(k - 1, 0)]), float(grid[min(k + 1, grid.size - 1)])
    return Peak(best, where, 0 if values.ndim == 1 else int(c) + 1)


def string_stability(response: Any, omega: np.ndarray, time: str) -> StringStability:
    r = ratios(response(omega))
    return StringStability(
        time,
        _peak(response, omega, "head_to_tail", r["head_to_tail"]),
        _peak(response, omega, "predecessor", r["predecessor"]),
        _peak(response, omega, "leader", r["leader"]),
        np.nanmax(r["leader"], axis=0),
    )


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
    cont = sy.continuous(pl, J, tau)
    roots, deflated = sy.continuous_roots(cont, pl.ring)
    disc = sy.one_step(pl, J, steps)
    P = disc.P
    if pl.ring:
        Q = sy.deflate(P, disc.mode, 1.0)
        deflated = deflated and Q is not None
        P = P if Q is None else Q
    dev = np.linalg.eigvals(P)
    rho = float(np.abs(dev).max()) if P.size else 0.0
    growth = math.log(rho) / pl.dt if rho > 0 else -math.inf
    strings = None
    if not pl.ring and string:
        wc = default_omega(pl.dt, False) if omega is None else np.asarray(omega, dtype=float)
        wd = default_omega(pl.dt, True) if omega is None else np.asarray(omega, dtype=float)
        strings = {
            "continuous": string_stability(lambda w: sy.response_continuous(cont, w), wc, "continuous"),
            "discrete": string_stability(
                lambda w: sy.response_discrete(disc, w, pl.dt, int(steps[-1])), wd, "discrete"
            ),
        }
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
        verdict(roots.max_real),
        rho,
        growth,
        verdict(growth),
        deflated,
        strings,
        dev,
    )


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


__all__ = ["PlatoonAnalysis", "analyse_platoon", "analyse_scenario", "scenario_laws", "string_stability", "verdict"]
