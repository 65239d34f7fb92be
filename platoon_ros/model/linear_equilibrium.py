"""The Fleet's view of one controller on N vehicles, its numerical Jacobian and its equilibria
(``model.linear``'s first half; see that module for the method).

:class:`Assembly` builds every vehicle's Observation exactly as ``model.fleet.Fleet`` does
(predecessor, leader, second_ahead, the ring's wrap through x + L, the open road's
extrapolation x_N + (x_N - x_{N-1}) for vehicle N-1, the ring leader on ``ring_closure``,
``vehicles_to_leader``); :func:`jacobian` differentiates the commands by central differences;
:func:`ring_equilibrium` and :func:`open_equilibrium` solve for the equilibrium on the
controller itself. Vehicles are indexed 0..N-1 (the leader is N - 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model.controllers.base import Controller, Neighbour, Observation
from platoon_ros.model.fleet import NUMPY_OPS, array_V
from platoon_ros.model.linear_solve import EquilibriumError as EquilibriumError
from platoon_ros.model.linear_solve import bracket_root, check_road, continue_in_delay, is_number

LINKS = ("leader", "predecessor")
SOURCES = ("predecessor", "leader", "second_ahead")
FIELDS = ("position", "velocity", "acceleration")


# --------------------------------------------------------------------------- the platoon as the Fleet sees it


class Assembly:
    """One controller on N vehicles: the Fleet's Observation assembly on (batch, N) arrays."""

    def __init__(
        self,
        controller: Controller,
        params: Mapping[str, Any],
        V: Any,
        count: int,
        ring_length: float | None,
        dt: float,
        vehicle_length: float = 5.0,
    ):
        if isinstance(count, bool) or not isinstance(count, int) or count < 2:
            raise InputError(f"count = {count!r}: must be an integer >= 2")
        check_road(ring_length, dt, vehicle_length)
        self.law, self.k = controller, _checked_params(controller, params)
        self.V, self.n, self.L, self.dt = array_V(V), count, ring_length, float(dt)
        self.ring = ring_length is not None
        self.vehicle_length = float(vehicle_length)
        try:
            self.closure = controller.ring_closure(self.k) if self.ring else None
        except NotImplementedError as err:  # a law that reads more than its predecessor, without a closure
            raise InputError(f"{controller.name} on the ring: {err}") from None
        laws = [self.law] + ([self.closure[0]] if self.closure else [])
        self.reads = tuple((s, f) for s in SOURCES for f in FIELDS if any(f in law.reads(s) for law in laws))
        to_leader = (count - np.arange(1, count + 1)).astype(float)
        to_leader[-1] = 1.0  # the leader's column: as the Fleet, avoid 0 / 0
        self.to_leader = to_leader

    @property
    def dynamic(self) -> np.ndarray:
        """Indices of the vehicles whose state evolves (the open-road leader is an input)."""
        return np.arange(self.n if self.ring else self.n - 1)

    def assemble(self, x: np.ndarray, delivered: Mapping[str, np.ndarray]) -> dict[tuple[str, str], np.ndarray]:
        """Each (source, field) the laws read, per vehicle, from every sender's delivered ``field``
        (batch, N), exactly as ``Fleet._neighbour`` and ``Fleet.commands`` build them."""
        return assemble(self.n, self.L, self.reads, x, delivered)

    def sender_map(self, src: str, f: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """d(assembled field of vehicle i) = c_sender[i] d(delivered f of sender[i]) + c_own[i] d(own f)."""
        return sender_map(self.n, self.ring, src, f)

    def accelerations(self, x: np.ndarray, v: np.ndarray, nb: Mapping[tuple[str, str], np.ndarray]) -> np.ndarray:
        """Every vehicle's command (batch, N) from assembled neighbour fields; the open-road leader's
        column is not a law's (it is prescribed) and is left as the follower law computes it."""

        def obs() -> Observation:
            hood = {s: Neighbour(**{f: nb[(s, f)].copy() for (s2, f) in self.reads if s2 == s}) for s in SOURCES}
            return Observation(
                position=x.copy(),
                velocity=v.copy(),
                vehicles_to_leader=self.to_leader,
                V=self.V,
                ops=NUMPY_OPS,
                dt=self.dt,
                vehicle_length=self.vehicle_length,
                predecessor=hood["predecessor"],
                leader=hood["leader"],
                second_ahead=hood["second_ahead"],
            )

        out = np.array(np.broadcast_to(self.law.acceleration(self.k, obs()), x.shape), dtype=float)
        if self.closure is not None:
            law, k = self.closure
            out[:, -1] = np.broadcast_to(law.acceleration(k, obs()), x.shape)[:, -1]
        return out

    def at_rest(self, x: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Commands (batch, N) in a relative equilibrium: every vehicle at v (batch, 1), sender k's
        broadcast tau[k] seconds old (delivered position x_k - v tau_k, velocity v, acceleration 0)."""
        vv = np.broadcast_to(v, x.shape).astype(float)
        delivered = {"position": x - vv * tau[None, :], "velocity": vv.copy(), "acceleration": np.zeros_like(x)}
        return self.accelerations(x, vv, self.assemble(x, delivered))


def assemble(
    n: int, L: float | None, reads: Any, x: np.ndarray, delivered: Mapping[str, np.ndarray]
) -> dict[tuple[str, str], np.ndarray]:
    """Each (source, field) of ``reads``, per vehicle (batch, N), from every sender's delivered field,
    as the Fleet builds it (ring: wrap at x + L, L None: the open road's extrapolation)."""
    ring, out = L is not None, {}
    for src, f in reads:
        seen = delivered[f]
        if src == "leader":
            buf = np.repeat(seen[:, -1:], n, axis=1)
            if ring:  # the ring leader's leader is vehicle 1, at x_1 + L
                buf[:, -1] = seen[:, 0] + L if f == "position" else seen[:, 0]
            out[(src, f)] = buf
            continue
        shift = 1 if src == "predecessor" else 2
        buf = np.empty_like(seen)
        buf[:, :-shift] = seen[:, shift:]
        for col, sender in ((n - 1, 0),) if shift == 1 else ((n - 2, 0), (n - 1, 1)):
            if col < 0:
                continue
            if ring:
                buf[:, col] = seen[:, sender] + L if f == "position" else seen[:, sender]
            elif shift == 2 and col == n - 2 and f == "position":
                buf[:, col] = 2.0 * seen[:, -1] - x[:, -2]  # one vehicle ahead: x_N + (x_N - x_{N-1})
            else:
                buf[:, col] = seen[:, -1]
        out[(src, f)] = buf
    return out


def sender_map(n: int, ring: bool, src: str, f: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """d(assembled field of vehicle i) = c_sender[i] d(delivered f of sender[i]) + c_own[i] d(own f)."""
    i = np.arange(n)
    c_sender, c_own = np.ones(n), np.zeros(n)
    if src == "leader":
        sender = np.full(n, n - 1)
        if ring:
            sender[-1] = 0
        return sender, c_sender, c_own
    shift = 1 if src == "predecessor" else 2
    sender = i + shift
    if ring:
        sender %= n
    else:
        sender = np.minimum(sender, n - 1)
        if shift == 2 and f == "position":
            c_sender[n - 2], c_own[n - 2] = 2.0, -1.0
    return sender, c_sender, c_own


def _checked_params(controller: Controller, params: Mapping[str, Any]) -> dict[str, float]:
    known = {p.name: p for p in controller.params}
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise InputError(f"{controller.name}: unknown parameter {unknown[0]!r} (known: {', '.join(known) or 'none'})")
    k = controller.defaults() | dict(params)
    for name, prm in known.items():
        why = prm.check(k[name])
        if why:
            raise InputError(f"{controller.name}: parameter {name} = {k[name]!r}: {why}")
    return {name: float(k[name]) for name in known}


# --------------------------------------------------------------------------- the Jacobian


@dataclass(frozen=True)
class Jacobian:
    """d a_i: ``own_position[i]`` dx_i + ``own_velocity[i]`` dv_i + sum_k ``delivered[f][i, k]`` dD_f,k,
    with D_f,k the ``f`` field of sender k's broadcast as delivered (through its link's delay)."""

    own_position: np.ndarray
    own_velocity: np.ndarray
    delivered: dict[str, np.ndarray]  # field -> (N, N)


def jacobian(pl: Assembly, x: np.ndarray, velocity: float, tau: np.ndarray, step: float = 1e-3) -> Jacobian:
    """Central differences at steps h and h/2, Richardson-extrapolated (error O(h^4)), in one call.
    The open-road leader's row is zero: its command is prescribed, not a law's."""
    n = pl.n
    vv = np.full((1, n), float(velocity))
    delivered = {"position": (x - velocity * tau)[None, :], "velocity": vv.copy(), "acceleration": np.zeros((1, n))}
    base = pl.assemble(x[None, :], delivered)
    variables = [("own", "position"), ("own", "velocity"), *pl.reads]
    signs = np.array([1.0, -1.0, 0.5, -0.5]) * step
    B = len(variables) * signs.size
    X = np.repeat(x[None, :], B, axis=0)
    Vv = np.repeat(vv, B, axis=0)
    nb = {key: np.repeat(val, B, axis=0) for key, val in base.items()}
    for j, var in enumerate(variables):
        rows = slice(j * signs.size, (j + 1) * signs.size)
        target = X if var == ("own", "position") else Vv if var == ("own", "velocity") else nb[var]
        target[rows] += signs[:, None]
    acc = pl.accelerations(X, Vv, nb).reshape(len(variables), signs.size, n)
    d_h = (acc[:, 0] - acc[:, 1]) / (2.0 * step)
    d_half = (acc[:, 2] - acc[:, 3]) / step
    d = (4.0 * d_half - d_h) / 3.0  # (variables, N)
    own_x, own_v = d[0].copy(), d[1].copy()
    out = {f: np.zeros((n, n)) for f in FIELDS}
    vehicles = np.arange(n)
    for j, (src, f) in enumerate(pl.reads, start=2):
        sender, c_sender, c_own = pl.sender_map(src, f)
        np.add.at(out[f], (vehicles, sender), d[j] * c_sender)
        if f == "position":
            own_x += d[j] * c_own
        elif f == "velocity":
            own_v += d[j] * c_own
    if not pl.ring:
        own_x[-1] = own_v[-1] = 0.0
        for f in FIELDS:
            out[f][-1] = 0.0
    return Jacobian(own_x, own_v, out)


# --------------------------------------------------------------------------- equilibria


@dataclass(frozen=True)
class Equilibrium:
    """Every vehicle at ``velocity``; positions at t = 0 (ring: x_N = L; open road: the leader at 0)."""

    position: np.ndarray
    velocity: float
    headway: np.ndarray  # x_{i+1} - x_i (ring leader: x_1 + L - x_N; open-road leader: NaN)
    residual: float  # the largest |commanded acceleration| left (m/s^2)


@dataclass(frozen=True)
class LinearModel:
    """The linearisation about ``equilibrium``, restricted to the dynamic vehicles, and its delays."""

    assembly: Assembly
    equilibrium: Equilibrium
    jacobian: Jacobian
    tau: np.ndarray  # per sender (s)
    delay_steps: np.ndarray  # per sender, d = round(tau / dt), as the channel uses them
    lag_tau: float = 0.0

    @property
    def m(self) -> int:
        return int(self.assembly.dynamic.size)


def link_delays(n: int, delay: Mapping[str, float] | None) -> np.ndarray:
    """tau per sender (s): the leader's broadcasts on the leader link, the others' on the predecessor link."""
    delay = dict(delay or {})
    for lk, t in delay.items():
        if lk not in LINKS:
            raise InputError(f"delay link {lk!r}: must be one of {', '.join(LINKS)}")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and t >= 0):
            raise InputError(f"delay[{lk!r}] = {t!r}: must be a finite number of seconds >= 0")
    tau = np.full(n, float(delay.get("predecessor", 0.0)))
    tau[-1] = float(delay.get("leader", 0.0))
    return tau


def ring_equilibrium(pl: Assembly, delay: Mapping[str, float] | None = None, steps: int = 8) -> Equilibrium:
    """The uniform flow (headway L/N, the v* where every command is 0), continued in the delay by Newton."""
    n, L = pl.n, float(pl.L or 0.0)
    h = L / n
    x = h * np.arange(1, n + 1, dtype=float)
    zero = np.zeros(n)

    def f(v: np.ndarray) -> np.ndarray:  # the first follower's command at speed v, uniform headways
        return pl.at_rest(np.repeat(x[None, :], v.size, axis=0), v[:, None], zero)[:, 0]

    guess = float(np.asarray(pl.V(np.array([h])), dtype=float)[0])
    v = bracket_root(f, guess if math.isfinite(guess) else 0.0, 1e-3, f"speed on the uniform ring (h = {h:g} m)")
    tau = link_delays(n, delay)
    if np.max(np.abs(pl.at_rest(x[None, :], np.array([[v]]), zero))) > 1e-9 or np.any(tau > 0):

        def solve(xv: tuple[np.ndarray, float], f: float) -> tuple[tuple[np.ndarray, float], bool]:
            x, v, ok = _newton_ring(pl, *xv, f * tau)
            return (x, v), ok

        x, v = continue_in_delay(solve, (x, v), tau, 1.0 / steps)
    return _equilibrium(pl, x, v, tau)


def _newton_ring(
    pl: Assembly, x: np.ndarray, v: float, tau: np.ndarray, tol: float = 1e-12, iters: int = 40
) -> tuple[np.ndarray, float, bool]:
    """Newton over x_1..x_{N-1} and v (x_N fixed: the translation), Jacobians from ``jacobian``."""
    for _ in range(iters):
        r = pl.at_rest(x[None, :], np.array([[v]]), tau)[0]
        if np.max(np.abs(r)) < tol:
            return x, v, True
        J = jacobian(pl, x, v, tau)
        Jx = np.diag(J.own_position) + J.delivered["position"]
        Jv = J.own_velocity + J.delivered["velocity"].sum(axis=1) - J.delivered["position"] @ tau
        M = np.column_stack([Jx[:, :-1], Jv])
        step = np.linalg.lstsq(M, -r, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            return x, v, False
        x = x.copy()
        x[:-1] += step[:-1]
        v += float(step[-1])
    r = pl.at_rest(x[None, :], np.array([[v]]), tau)[0]
    return x, v, bool(np.max(np.abs(r)) < 1e-9)


def open_equilibrium(pl: Assembly, leader_velocity: float, delay: Mapping[str, float] | None = None) -> Equilibrium:
    """The leader at 0 cruising at v0; follower N-1, then N-2, ..., at the gap where its command is 0."""
    if not is_number(leader_velocity):
        raise InputError(f"leader_velocity = {leader_velocity!r}: must be a finite number (m/s)")
    n, v0 = pl.n, float(leader_velocity)
    tau = link_delays(n, delay)
    x = np.zeros(n)
    hint = _gap_hint(pl.V, v0)
    for i in range(n - 2, -1, -1):

        def f(gaps: np.ndarray, i: int = i) -> np.ndarray:
            X = np.repeat(x[None, :], gaps.size, axis=0)
            X[:, : i + 1] = x[i + 1] - gaps[:, None] * (1.0 + np.arange(i, -1, -1))[None, :]
            return pl.at_rest(X, np.array([[v0]]), tau)[:, i]

        x[: i + 1] = x[i + 1] - bracket_root(f, hint, 1e-3, f"gap of vehicle {i + 1} behind a leader at {v0:g} m/s") * (
            1.0 + np.arange(i, -1, -1)
        )
    return _equilibrium(pl, x, v0, tau)


def _gap_hint(V: Any, v0: float) -> float:
    """Where to centre the gap search: the gap with V(g) nearest v0 (exact for OV-type laws)."""
    grid = np.geomspace(0.1, 1e4, 2001)
    values = np.asarray(V(grid.copy()), dtype=float)
    good = np.isfinite(values)
    return float(grid[good][np.argmin(np.abs(values[good] - v0))]) if good.any() else 20.0


def _equilibrium(pl: Assembly, x: np.ndarray, v: float, tau: np.ndarray) -> Equilibrium:
    hw = np.empty(pl.n)
    hw[:-1] = np.diff(x)
    hw[-1] = x[0] + pl.L - x[-1] if pl.ring else np.nan
    r = pl.at_rest(x[None, :], np.array([[v]]), tau)[0][pl.dynamic]
    return Equilibrium(x, float(v), hw, float(np.max(np.abs(r))))
