"""A platoon of possibly different vehicles, as the Fleet evaluates it: each vehicle its own
controller, parameters, memory and actuator lag; its equilibrium and its numerical Jacobian.

This generalises ``model.linear_equilibrium`` (one law on every vehicle, no memory) to what
``vehicles.overrides`` and ``vehicles.mix`` give: vehicle i runs ``laws[i]`` (the ring leader its
law's ``ring_closure``, as the Fleet's groups do), reads its own applied acceleration and command
of the step before (``obs.acceleration``, ``obs.command``), its memory (``obs.memory``) and the
delivered fields of its neighbours, including the broadcast command. Vehicles are indexed 0..N-1
(the leader is N - 1); the open-road leader is prescribed and has no law.

The state a vehicle's law sees at step j: x_j, v_j, alpha_{j-1} (applied), u_{j-1} (commanded),
its memory m_{j-1}; its outputs: u_j and m_j. The Jacobian differentiates both.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.errors import InputError
from platoon_ros.model.controllers.base import Controller, Neighbour, Observation
from platoon_ros.model.fleet import NUMPY_OPS, array_V
from platoon_ros.model.linear_equilibrium import SOURCES, _checked_params, _gap_hint, assemble, sender_map
from platoon_ros.model.linear_solve import EquilibriumError, bracket_root, check_road, is_number

FIELDS = ("position", "velocity", "acceleration", "command")
OWN = ("position", "velocity", "acceleration", "command")  # x_j, v_j, alpha_{j-1}, u_{j-1}
STEP = 1e-3


@dataclass(frozen=True)
class Member:
    """One vehicle: the law that computes its command (the ring leader's closure already applied)."""

    law: Controller
    k: dict[str, float]
    lag: float  # actuator lag tau (s); 0: the applied acceleration is the command


class MixedPlatoon:
    """N vehicles, each with its own law and lag, on a ring of length L or on the open road."""

    def __init__(
        self,
        laws: Sequence[tuple[Controller, Mapping[str, Any]]],
        V: Any,
        ring_length: float | None,
        dt: float,
        lags: Sequence[float] | None = None,
        vehicle_length: float = 5.0,
    ):
        n = len(laws)
        if n < 2:
            raise InputError(f"count = {n}: must be an integer >= 2")
        check_road(ring_length, dt, vehicle_length)
        lags = [0.0] * n if lags is None else list(lags)
        if len(lags) != n or not all(is_number(t) and t >= 0 for t in lags):
            raise InputError(f"lags = {lags!r}: must be {n} finite numbers of seconds >= 0")
        self.n, self.L, self.ring, self.dt = n, ring_length, ring_length is not None, float(dt)
        self.V, self.vehicle_length = array_V(V), float(vehicle_length)
        members, declared = [], set()
        for i, (law, params) in enumerate(laws):
            k = _checked_params(law, params)
            if self.ring or i < n - 1:  # the open-road leader's entry is not a law it runs
                declared.add((type(law), tuple(sorted(k.items()))))
            if self.ring and i == n - 1:
                try:
                    law, ck = law.ring_closure(k)
                except NotImplementedError as err:
                    raise InputError(f"{law.name} on the ring: {err}") from None
                k = _checked_params(law, ck)
            members.append(Member(law, k, float(lags[i])))
        self.members = members
        self.mixed = len(declared) > 1  # vehicles declared with different laws or parameters
        self.dynamic = np.arange(n if self.ring else n - 1)
        # memory columns: (vehicle, name), the dynamic vehicles' laws in order
        self.memory = [(int(i), name) for i in self.dynamic for name in members[i].law.memory]
        self.depth = int(max((len(members[i].law.memory) for i in self.dynamic), default=0))
        self.reads = tuple(
            (s, f) for s in SOURCES for f in FIELDS if any(f in members[i].law.reads(s) for i in self.dynamic)
        )
        groups: dict[tuple[Any, ...], list[int]] = {}
        for i in map(int, self.dynamic):
            m = members[i]
            groups.setdefault((type(m.law), m.law.name, tuple(sorted(m.k.items()))), []).append(int(i))
        self.groups = [(members[c[0]].law, members[c[0]].k, np.array(c)) for c in groups.values()]
        to_leader = (n - np.arange(1, n + 1)).astype(float)
        to_leader[-1] = 1.0  # as the Fleet: avoid 0 / 0 in the leader's column
        self.to_leader = to_leader

    @property
    def homogeneous(self) -> bool:
        return len(self.groups) == 1

    @property
    def lags(self) -> np.ndarray:
        return np.array([m.lag for m in self.members])

    def lag_factor(self) -> np.ndarray:
        """The engine's exact discrete lag: alpha_j = alpha_{j-1} + (u_j - alpha_{j-1}) c, c = 1 - exp(-dt/tau)."""
        tau = self.lags
        return np.where(tau > 0, -np.expm1(-self.dt / np.where(tau > 0, tau, 1.0)), 1.0)

    # --- evaluation ------------------------------------------------------------------------------
    def evaluate(
        self, own: Mapping[str, np.ndarray], mem: np.ndarray, nb: Mapping[tuple[str, str], np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Commands (B, N) and new memory (B, M) from own fields (B, N), memory (B, M) and the
        assembled neighbour fields; the open-road leader's command is left 0 (prescribed)."""
        B, n = own["position"].shape
        u = np.zeros((B, n))
        new_mem = np.zeros((B, len(self.memory)))
        for law, k, cols in self.groups:
            memory: dict[str, np.ndarray] = {}
            for c, (i, name) in enumerate(self.memory):
                if name in law.memory:
                    memory.setdefault(name, np.zeros((B, n)))[:, i] = mem[:, c]
            obs = Observation(
                position=own["position"].copy(),
                velocity=own["velocity"].copy(),
                vehicles_to_leader=self.to_leader,
                V=self.V,
                ops=NUMPY_OPS,
                dt=self.dt,
                vehicle_length=self.vehicle_length,
                acceleration=own["acceleration"].copy(),
                command=own["command"].copy(),
                memory={name: memory.get(name, np.zeros((B, n))) for name in law.memory},
                **self._hood(nb),
            )
            out = law.acceleration(k, obs)
            if law.memory:
                out, new = out
                for c, (i, name) in enumerate(self.memory):
                    if i in cols:
                        new_mem[:, c] = np.broadcast_to(new[name], (B, n))[:, i]
            u[:, cols] = np.broadcast_to(out, (B, n))[:, cols]
        return u, new_mem

    def _hood(self, nb: Mapping[tuple[str, str], np.ndarray]) -> dict[str, Any]:
        """The Observation's neighbours from the assembled fields."""
        return {s: Neighbour(**{f: nb[(s2, f)].copy() for (s2, f) in self.reads if s2 == s}) for s in SOURCES}

    def residual(self, x: np.ndarray, v: np.ndarray, mem: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """At a relative equilibrium (everyone at v (B, 1), sender k's broadcast tau_k old, no
        acceleration, no command): the dynamic vehicles' commands and m_new - m, (B, m + M)."""
        vv = np.broadcast_to(v, x.shape).astype(float)
        zero = np.zeros_like(x)
        delivered = {"position": x - vv * tau[None, :], "velocity": vv.copy(), "acceleration": zero, "command": zero}
        own = {"position": x, "velocity": vv, "acceleration": zero, "command": zero}
        u, new = self.evaluate(own, mem, assemble(self.n, self.L, self.reads, x, delivered))
        return np.hstack([u[:, self.dynamic], new - mem])


# --------------------------------------------------------------------------- equilibria


@dataclass(frozen=True)
class MixedEquilibrium:
    position: np.ndarray
    velocity: float
    headway: np.ndarray  # x_{i+1} - x_i (ring leader: x_1 + L - x_N; open-road leader: NaN)
    memory: np.ndarray
    residual: float


def _newton(f: Any, z: np.ndarray, tol: float = 1e-11, iters: int = 50, h: float = 1e-6) -> tuple[np.ndarray, bool]:
    """Newton on a vectorised residual f(Z (B, p)) -> (B, q), the Jacobian by central differences."""
    p = z.size
    for _ in range(iters):
        r = f(z[None, :])[0]
        if np.max(np.abs(r)) < tol:
            return z, True
        Z = np.repeat(z[None, :], 2 * p, axis=0)
        Z[np.arange(p), np.arange(p)] += h
        Z[p + np.arange(p), np.arange(p)] -= h
        R = f(Z)
        J = ((R[:p] - R[p:]) / (2 * h)).T
        step = np.linalg.lstsq(J, -r, rcond=None)[0]
        if not np.all(np.isfinite(step)):
            return z, False
        z = z + step
    return z, bool(np.max(np.abs(f(z[None, :])[0])) < 1e-9)


def open_equilibrium(pl: MixedPlatoon, leader_velocity: float, tau: np.ndarray) -> MixedEquilibrium:
    """The leader at 0 cruising at v0; followers front to back, each at the gap where its own law
    commands 0 (memory 0), then Newton on (x_1..x_{N-1}, memory) with every law at once."""
    if not is_number(leader_velocity):
        raise InputError(f"leader_velocity = {leader_velocity!r}: must be a finite number (m/s)")
    n, v0, M = pl.n, float(leader_velocity), len(pl.memory)
    x = np.zeros(n)
    hint = _gap_hint(pl.V, v0)
    zero_mem = np.zeros((1, M))
    for i in range(n - 2, -1, -1):

        def f(gaps: np.ndarray, i: int = i) -> np.ndarray:
            X = np.repeat(x[None, :], gaps.size, axis=0)
            X[:, : i + 1] = x[i + 1] - gaps[:, None] * (1.0 + np.arange(i, -1, -1))[None, :]
            return pl.residual(X, np.array([[v0]]), np.repeat(zero_mem, gaps.size, axis=0), tau)[:, i]

        g = bracket_root(f, hint, 1e-3, f"gap of vehicle {i + 1} behind a leader at {v0:g} m/s")
        x[: i + 1] = x[i + 1] - g * (1.0 + np.arange(i, -1, -1))
    if M:

        def res(Z: np.ndarray) -> np.ndarray:
            X = np.concatenate([Z[:, : n - 1], np.zeros((Z.shape[0], 1))], axis=1)
            return pl.residual(X, np.array([[v0]]), Z[:, n - 1 :], tau)

        z, ok = _newton(res, np.concatenate([x[:-1], np.zeros(M)]))
        if not ok:
            raise EquilibriumError(f"Newton found no equilibrium of the laws' memory behind a leader at {v0:g} m/s")
        x, mem = np.append(z[: n - 1], 0.0), z[n - 1 :]
    else:
        mem = np.zeros(0)
    return _equilibrium(pl, x, v0, mem, tau)


def _equilibrium(pl: MixedPlatoon, x: np.ndarray, v: float, mem: np.ndarray, tau: np.ndarray) -> MixedEquilibrium:
    hw = np.empty(pl.n)
    hw[:-1] = np.diff(x)
    hw[-1] = x[0] + pl.L - x[-1] if pl.ring else np.nan
    r = pl.residual(x[None, :], np.array([[v]]), mem[None, :], tau)[0]
    return MixedEquilibrium(x, float(v), hw, mem, float(np.max(np.abs(r))) if r.size else 0.0)


# --------------------------------------------------------------------------- the Jacobian


@dataclass(frozen=True)
class MixedJacobian:
    """Outputs r = (u_0..u_{N-1}, memory columns); ``own[f][r]``: d out_r / d own f of r's vehicle;
    ``memory[r, c]``: d out_r / d m_c; ``delivered[f][r, k]``: d out_r / d (sender k's delivered f)."""

    own: dict[str, np.ndarray]
    memory: np.ndarray
    delivered: dict[str, np.ndarray]
    kinks: tuple[int, ...] = ()  # vehicles (0-based) whose law has a kink at the equilibrium


def jacobian(
    pl: MixedPlatoon, eq: MixedEquilibrium, tau: np.ndarray, step: float = STEP, side: int = 0
) -> MixedJacobian:
    """Central differences at h and h/2, Richardson-extrapolated; the open-road leader's rows are 0.
    ``side`` +1 / -1: one-sided differences instead, for a law on a kink: the side where the gaps and
    the closing speeds grow (+1: each neighbour's field up, the vehicle's own down) or shrink (-1)."""
    n, M = pl.n, len(pl.memory)
    x, v = eq.position[None, :], eq.velocity
    vv = np.full((1, n), v)
    zero = np.zeros((1, n))
    delivered = {"position": x - v * tau[None, :], "velocity": vv.copy(), "acceleration": zero, "command": zero}
    base_nb = assemble(n, pl.L, pl.reads, x, delivered)
    base_own = {"position": x, "velocity": vv, "acceleration": zero, "command": zero}
    variables: list[tuple[str, Any]] = [("own", f) for f in OWN] + [("memory", q) for q in range(pl.depth)]
    variables += list(pl.reads)
    signs = np.array([1.0, -1.0, 0.5, -0.5, 0.0]) * step
    B = len(variables) * signs.size
    own = {f: np.repeat(a, B, axis=0) for f, a in base_own.items()}
    mem = np.repeat(eq.memory[None, :], B, axis=0)
    nb = {key: np.repeat(val, B, axis=0) for key, val in base_nb.items()}
    slot = np.array([pl.members[i].law.memory.index(name) for i, name in pl.memory], dtype=int)
    for j, (kind, what) in enumerate(variables):
        rows = slice(j * signs.size, (j + 1) * signs.size)
        if kind == "own":
            own[what][rows] += signs[:, None]
        elif kind == "memory":
            mem[rows][:, slot == what] += signs[:, None]
        else:
            nb[(kind, what)][rows] += signs[:, None]
    u, new = pl.evaluate(own, mem, nb)
    out = np.hstack([u, new]).reshape(len(variables), signs.size, n + M)
    d = (4.0 * (out[:, 2] - out[:, 3]) / step - (out[:, 0] - out[:, 1]) / (2.0 * step)) / 3.0
    # one-sided slopes on (h/2, h) and (-h, -h/2): they differ where the law is not differentiable
    right, left = (out[:, 0] - out[:, 2]) / (0.5 * step), (out[:, 3] - out[:, 1]) / (0.5 * step)
    if side:  # one-sided differences at h and h/2 from the point itself, Richardson-extrapolated
        up = (4.0 * (out[:, 2] - out[:, 4]) - (out[:, 0] - out[:, 4])) / step
        down = -(4.0 * (out[:, 3] - out[:, 4]) - (out[:, 1] - out[:, 4])) / step
        # the side is that of the gaps and closing speeds: a vehicle's own fields enter them with the
        # opposite sign of its neighbours' (the right side: the predecessor draws away)
        own_side = np.array([-side if kind == "own" else side for kind, _ in variables])
        d = np.where((own_side > 0)[:, None], up, down)
    kinked = np.any(np.abs(right - left) > 0.05 * (np.abs(right) + np.abs(left)) + 1e-6, axis=0)
    owner = np.concatenate([np.arange(n), np.array([i for i, _ in pl.memory], dtype=int)])
    kinks = tuple(sorted({int(owner[r]) for r in np.nonzero(kinked)[0] if owner[r] in pl.dynamic}))
    J_own = {f: d[j].copy() for j, f in enumerate(OWN)}
    J_mem = np.zeros((n + M, M))
    for q in range(pl.depth):
        for c in np.nonzero(slot == q)[0]:
            rows = owner == pl.memory[c][0]
            J_mem[rows, c] = d[len(OWN) + q][rows]
    J_del = {f: np.zeros((n + M, n)) for f in FIELDS}
    r = np.arange(n + M)
    for j, (src, f) in enumerate(pl.reads, start=len(OWN) + pl.depth):
        sender, c_sender, c_own = sender_map(n, pl.ring, src, f)
        np.add.at(J_del[f], (r, sender[owner]), d[j] * c_sender[owner])
        J_own[f] += d[j] * c_own[owner]
    if not pl.ring:
        for a in (*J_own.values(), J_mem, *J_del.values()):
            a[n - 1] = 0.0
    return MixedJacobian(J_own, J_mem, J_del, kinks)


__all__ = [
    "Member",
    "MixedPlatoon",
    "MixedEquilibrium",
    "MixedJacobian",
    "open_equilibrium",
    "jacobian",
]
