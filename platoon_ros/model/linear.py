"""Linear stability of ANY controller, by numerical linearisation of its own acceleration function.

``model.stability`` builds the linearisation by hand from the paper laws' terms; this module
needs only a :class:`~platoon_ros.model.controllers.base.Controller`. It evaluates the
controller exactly as the Fleet does (the same Observation assembly: predecessor, leader,
second_ahead with the ring's wrap and the open road's extrapolation, the ring leader on
``ring_closure``, ``vehicles_to_leader``) and

1. finds the equilibrium: on the ring the uniform flow (headway L/N, the speed v* at which
   the commanded acceleration is 0, by a scalar root finder on the controller), continued in
   the delay by Newton when a link is delayed; on the open road, behind a leader cruising at
   v0, each follower's gap at which its acceleration is 0 (front to back, scalar roots);
2. differentiates each vehicle's acceleration with respect to its own position and velocity
   and to every field it reads of every sender's delivered broadcast (central differences,
   Richardson-extrapolated, all vehicles in one vectorised call);
3. gives the continuous-time eigenvalues (delays at zero) and the exact one-step map of the
   engine's integrator with the channel's delay lines (``model.linear_string`` adds the open
   road's frequency responses).

Vehicles are indexed 0..N-1 here (vehicle i of the paper is index i - 1; the leader is N - 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model.controllers.base import Controller
from platoon_ros.model.integrator import linear_step
from platoon_ros.model.linear_equilibrium import (
    FIELDS,
    LINKS,
    SOURCES,
    Assembly,
    Equilibrium,
    EquilibriumError,
    Jacobian,
    LinearModel,
    jacobian,
    link_delays,
    open_equilibrium,
    ring_equilibrium,
)
from platoon_ros.model.linear_mixed import PlatoonAnalysis, analyse_platoon, analyse_scenario
from platoon_ros.model.linear_systems import deflate

__all__ = [
    "FIELDS",
    "LINKS",
    "SOURCES",
    "NEUTRAL",
    "Assembly",
    "Equilibrium",
    "EquilibriumError",
    "Jacobian",
    "jacobian",
    "link_delays",
    "open_equilibrium",
    "ring_equilibrium",
    "LinearModel",
    "state_matrix",
    "one_step_map",
    "deflate",
    "Analysis",
    "linearise",
    "analyse",
    "verdict",
    "PlatoonAnalysis",
    "analyse_platoon",
    "analyse_scenario",
]
NEUTRAL = 1e-9  # |growth rate| (1/s) below which the verdict is "neutral" (README "Stability analysis")


def verdict(growth: float) -> str:
    return "stable" if growth < -NEUTRAL else "unstable" if growth > NEUTRAL else "neutral"


# --------------------------------------------------------------------------- the state-space forms


def state_matrix(lm: LinearModel) -> np.ndarray:
    """Continuous time with every delay at zero: z = (y, y') (and the applied acceleration with a lag).

    a = Kp y + Kv y' + Ga a without a lag (solved for a); with a lag tau_a: tau_a a' = Kp y + Kv y' + Ga a - a.
    """
    m, J = lm.m, lm.jacobian
    Kp = np.diag(J.own_position[:m]) + J.delivered["position"][:m, :m]
    Kv = np.diag(J.own_velocity[:m]) + J.delivered["velocity"][:m, :m]
    Ga = J.delivered["acceleration"][:m, :m]
    eye = np.eye(m)
    if lm.lag_tau > 0:
        A = np.zeros((3 * m, 3 * m))
        A[:m, m : 2 * m] = eye
        A[m : 2 * m, 2 * m :] = eye
        A[2 * m :, :m] = Kp / lm.lag_tau
        A[2 * m :, m : 2 * m] = Kv / lm.lag_tau
        A[2 * m :, 2 * m :] = (Ga - eye) / lm.lag_tau
        return A
    S = np.linalg.solve(eye - Ga, np.hstack([Kp, Kv])) if np.any(Ga) else np.hstack([Kp, Kv])
    A = np.zeros((2 * m, 2 * m))
    A[:m, m:] = eye
    A[m:] = S
    return A


def one_step_map(lm: LinearModel) -> tuple[np.ndarray, np.ndarray]:
    """The exact map of the engine's step with the channel's delay lines; returns (P, translation mode).

    a_j = X y_j + W w_j + sum_k [Gp y_k[j - d_k] + Gv w_k[j - d_k] + Ga a_k[j - d_k - 1]] (a message of step
    s carries x_s, v_s and the acceleration applied from s - 1 to s); w_{j+1} = w_j + dt a_j;
    y_{j+1} = y_j + dt (w_j + w_{j+1}) / 2. State: y_j, w_j, then the histories of the senders each
    delayed field reads, newest first.
    """
    if lm.lag_tau > 0:
        raise NotImplementedError("the engine has no actuator lag yet: its one-step map is not defined")
    m, J, dt = lm.m, lm.jacobian, lm.assembly.dt
    d = lm.delay_steps[:m]
    lag = {"position": d, "velocity": d, "acceleration": d + 1}
    G = {f: J.delivered[f][:m, :m] for f in FIELDS}
    # history lines: field -> (senders, depth, first row)
    lines: dict[str, tuple[np.ndarray, int, int]] = {}
    size = 2 * m
    for f in FIELDS:
        used = np.nonzero(np.any(G[f] != 0, axis=0) & (lag[f] > 0))[0]
        if used.size:
            depth = int(lag[f][used].max())
            lines[f] = (used, depth, size)
            size += used.size * depth
    A = np.zeros((m, size))  # a_j = A @ state
    A[:, :m] = np.diag(J.own_position[:m])
    A[:, m : 2 * m] = np.diag(J.own_velocity[:m])
    for f, now in (("position", 0), ("velocity", m)):
        current = lag[f] == 0
        A[:, now : now + m][:, current] += G[f][:, current]
    for f, (senders, _, first) in lines.items():
        for col, k in enumerate(senders):
            A[:, first + (lag[f][k] - 1) * senders.size + col] += G[f][:, k]
    P = np.zeros((size, size))
    linear_step(P, A, m, dt)
    mode = np.zeros(size)
    mode[:m] = 1.0
    for f, (senders, depth, first) in lines.items():
        ns = senders.size
        newest = first + np.arange(ns)
        if f == "position":
            P[newest, senders] = 1.0
            mode[first : first + ns * depth] = 1.0
        elif f == "velocity":
            P[newest, m + senders] = 1.0
        else:
            P[newest] = A[senders]
        for blk in range(1, depth):
            rows = first + blk * ns + np.arange(ns)
            P[rows, rows - ns] = 1.0
    return P, mode


def translation_mode_continuous(lm: LinearModel, size: int) -> np.ndarray:
    mode = np.zeros(size)
    mode[: lm.m] = 1.0
    return mode


# --------------------------------------------------------------------------- the analysis


@dataclass(frozen=True)
class Analysis:
    """Everything ``analyse`` finds. Growth rates in 1/s; ``spectral_radius`` per step (zero mode out).

    ``zero_mode_deflated``: the ring's translation mode (eigenvalue 0, or 1 for the map) was removed
    exactly; false on the open road (there is none) or for a law that is not translation invariant.
    ``spectral_radius`` is None with an actuator lag (the engine's discrete lag is not defined yet).
    """

    model: LinearModel
    eigenvalues: np.ndarray
    max_real: float
    verdict: str
    discrete_eigenvalues: np.ndarray | None
    spectral_radius: float | None
    discrete_growth: float | None
    discrete_verdict: str | None
    zero_mode_deflated: bool
    string: dict[str, Any] | None  # "continuous", "discrete" -> linear_string.StringStability (open road)

    @property
    def equilibrium(self) -> Equilibrium:
        return self.model.equilibrium

    @property
    def jacobian(self) -> Jacobian:
        return self.model.jacobian

    def as_dict(self) -> dict[str, Any]:
        """A JSON-ready summary (no arrays of eigenvalues beyond the rightmost few)."""
        eq = self.equilibrium
        rightmost = self.eigenvalues[np.argsort(-self.eigenvalues.real)][:6]
        return {
            "law": self.model.assembly.law.name,
            "params": dict(self.model.assembly.k),
            "count": self.model.assembly.n,
            "ring": self.model.assembly.ring,
            "equilibrium": {
                "velocity": eq.velocity,
                "headway": [None if math.isnan(h) else float(h) for h in eq.headway],
                "residual": eq.residual,
            },
            "delay": {
                "leader": float(self.model.tau[-1]),
                "predecessor": float(self.model.tau[0]),
                "leader_steps": int(self.model.delay_steps[-1]),
                "predecessor_steps": int(self.model.delay_steps[0]),
            },
            "lag_tau": self.model.lag_tau,
            "continuous": {
                "max_real": self.max_real,
                "verdict": self.verdict,
                "rightmost": [[float(z.real), float(z.imag)] for z in rightmost],
                "delays": "set to zero (delay equation roots: model.delay)",
            },
            "discrete": None
            if self.spectral_radius is None
            else {
                "spectral_radius": self.spectral_radius,
                "growth": self.discrete_growth,
                "verdict": self.discrete_verdict,
            },
            "zero_mode_deflated": self.zero_mode_deflated,
            "string": None if self.string is None else {k: v.as_dict() for k, v in self.string.items()},
        }


def linearise(
    controller: Controller,
    params: Mapping[str, Any],
    V: Any,
    count: int,
    ring_length: float | None,
    dt: float,
    delay: Mapping[str, float] | None = None,
    lag_tau: float = 0.0,
    *,
    leader_velocity: float | None = None,
    vehicle_length: float = 5.0,
    step: float = 1e-3,
) -> LinearModel:
    """The equilibrium and the numerical Jacobian there (see ``analyse`` for the arguments)."""
    if (
        isinstance(lag_tau, bool)
        or not isinstance(lag_tau, (int, float))
        or not (math.isfinite(lag_tau) and lag_tau >= 0)
    ):
        raise InputError(f"lag_tau = {lag_tau!r}: must be a finite number of seconds >= 0")
    if controller.memory or any("command" in i.fields for i in controller.inputs):
        raise InputError(
            f"{controller.name}: a law with memory or that reads a broadcast command is not linearised "
            "by linear.analyse (linear.analyse_platoon does it)"
        )
    pl = Assembly(controller, params, V, count, ring_length, dt, vehicle_length)
    tau = link_delays(count, delay)
    if pl.ring:
        eq = ring_equilibrium(pl, delay)
    else:
        if leader_velocity is None:
            raise InputError("open road: leader_velocity (the leader's cruising speed v0) is required")
        eq = open_equilibrium(pl, leader_velocity, delay)
    J = jacobian(pl, eq.position, eq.velocity, tau, step)
    return LinearModel(pl, eq, J, tau, np.rint(tau / pl.dt).astype(int), float(lag_tau))


def analyse(
    controller: Controller,
    params: Mapping[str, Any],
    V: Any,
    count: int,
    ring_length: float | None,
    dt: float,
    delay: Mapping[str, float] | None = None,
    lag_tau: float = 0.0,
    *,
    leader_velocity: float | None = None,
    vehicle_length: float = 5.0,
    omega: Any = None,
    string: bool = True,
) -> Analysis:
    """Linear stability of ``controller`` (any registered or user law) on N = ``count`` vehicles.

    ``ring_length``: L of the ring, or None for the open road behind a leader cruising at
    ``leader_velocity``; ``delay``: seconds per link {"leader": s, "predecessor": s} (whole steps
    d = round(s / dt) in discrete time); ``lag_tau``: a first-order actuator lag (continuous time
    only, for now). Bad arguments raise InputError; no equilibrium, EquilibriumError.
    """
    from platoon_ros.model import linear_string as ls

    lm = linearise(
        controller,
        params,
        V,
        count,
        ring_length,
        dt,
        delay,
        lag_tau,
        leader_velocity=leader_velocity,
        vehicle_length=vehicle_length,
    )
    ring = lm.assembly.ring
    A = state_matrix(lm)
    deflated = False
    if ring:
        B = deflate(A, translation_mode_continuous(lm, A.shape[0]), 0.0)
        deflated = B is not None
        A = A if B is None else B
    ev = np.linalg.eigvals(A)
    max_real = float(ev.real.max())
    dev = rho = growth = dverdict = None
    if lm.lag_tau == 0:
        P, mode = one_step_map(lm)
        if ring:
            Q = deflate(P, mode, 1.0)
            deflated = deflated and Q is not None
            P = P if Q is None else Q
        dev = np.linalg.eigvals(P)
        rho = float(np.abs(dev).max())
        growth = math.log(rho) / lm.assembly.dt if rho > 0 else -math.inf
        dverdict = verdict(growth)
    strings = None
    if not ring and string:
        strings = {"continuous": ls.string_stability(lm, False, omega)}
        if lm.lag_tau == 0:
            strings["discrete"] = ls.string_stability(lm, True, omega)
    return Analysis(lm, ev, max_real, verdict(max_real), dev, rho, growth, dverdict, deflated, strings)
