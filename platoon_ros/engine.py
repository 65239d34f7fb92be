"""The in-process reference engine: a whole scenario integrated with numpy, no ROS graph.

It is the oracle the distributed runtime is tested against, and the engine for sweeps:
``simulate(s, a=..., b=...)`` runs many sensitivities at once, vectorised across runs
and vehicles. It models the same channel (``model.channel``), the same disturbances and
the same faults (``model.faults``: channel faults after the receivers' validation, OVM
fallback while the leader is stale, the timeout policy for dead vehicles) as the world
node, so a lockstep ROS run equals it step for step.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from platoon_ros.model import world
from platoon_ros.model.faults import FALLBACK_LAW, FaultPlan
from platoon_ros.model.optimal_velocity import CosineOV
from platoon_ros.model.platoon import Platoon, channel_plan, disturbance_plan, initial_state


@dataclass
class RunResult:
    """Histories have shape (steps + 1, runs, count); ``acceleration[j]`` is applied from j to j + 1."""

    scenario: dict
    time: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    collisions: list[tuple[int, int, int, float]] = field(default_factory=list)  # (run, step, vehicle, headway)

    def run(self, r: int = 0) -> "RunResult":
        """One run of a sweep, keeping the (steps + 1, 1, count) shape."""
        sl = slice(r, r + 1)
        return RunResult(self.scenario, self.time, self.position[:, sl], self.velocity[:, sl],
                         self.acceleration[:, sl], [c for c in self.collisions if c[0] == r])


def simulate(s: dict, a=None, b=None) -> RunResult:
    """Integrate a resolved scenario. ``a`` and ``b`` (arrays of equal length R) sweep the sensitivities."""
    p = Platoon.from_scenario(s)
    a_arr = np.atleast_1d(np.asarray(p.a if a is None else a, dtype=float))
    b_arr = np.atleast_1d(np.asarray(p.b if b is None else b, dtype=float))
    a_arr, b_arr = np.broadcast_arrays(a_arr, b_arr)
    runs, n, steps = a_arr.size, p.count, p.steps

    pos = np.empty((steps + 1, runs, n))
    vel = np.empty((steps + 1, runs, n))
    acc = np.empty((steps + 1, runs, n))
    x0, v0 = initial_state(s)
    pos[0], vel[0] = x0, v0

    faults = FaultPlan.from_scenario(s, channel_plan(s))
    plan = faults.channel  # what receivers hold once they have rejected invalid copies
    ideal = plan.ideal and not faults.changes_channel
    dist = disturbance_plan(s)
    profile = world.leader_profile(p)
    laws = _Laws(p, a_arr, b_arr)
    fallback = _Laws(replace(p, model=FALLBACK_LAW), a_arr, b_arr) if faults.degraded.any() else None
    spare = np.empty((runs, n))

    for j in range(steps + 1):
        world.override_velocity(dist, j, vel[j])
        x, v = pos[j], vel[j]
        seen = x if ideal else plan.delivered_positions(j, pos, vel)
        leader_next = None if profile is None else profile[j + 1]
        laws.accelerations(x, v, seen, leader_next, out=acc[j])
        if fallback is not None and faults.degraded[j]:  # followers on OVM while the leader is stale
            fallback.accelerations(x, v, seen, leader_next, out=spare)
            acc[j][:, :-1] = spare[:, :-1]
        if faults.kills:
            faults.apply_timeouts(j, acc[j], v, acc[j - 1] if j else None)
        world.apply_overrides(dist, j, acc[j])
        if j < steps:
            pos[j + 1], vel[j + 1] = world.advance(p, dist, j, x, v, acc[j], profile)

    time = np.arange(steps + 1) * p.dt
    return RunResult(s, time, pos, vel, acc, find_collisions(pos, p))


class _Laws:
    """Every vehicle's command at one step, for all runs at once, computed in place.

    The arithmetic is exactly that of ``control.follower_acceleration`` and
    ``control.ring_leader_acceleration`` (same operations in the same order, so the same
    bits), laid out for speed: each law's argument of V is built for all N columns of the
    contiguous (runs, N) arrays (the leader's column holding its own ring-closure argument),
    V is evaluated once over the whole block, and no array is allocated per step.
    """

    def __init__(self, p: Platoon, a: np.ndarray, b: np.ndarray):
        runs, n = a.size, p.count
        self.p, self.n, self.model = p, n, p.model
        self.two_terms = p.model in ("tovm", "fovm")
        self.uses_leader_gap = p.model in ("povm", "tovm")
        self.shape = (runs, n)
        # Sensitivities per (run, vehicle); the ring leader closes with a + b under tovm.
        self.A = np.repeat(a[:, None], n, axis=1)
        if p.ring and p.model == "tovm":
            self.A[:, -1] = a + b
        self.B = np.repeat(b[:, None], n, axis=1)
        to_leader = (n - np.arange(1, n + 1)).astype(float)
        to_leader[-1] = 1.0  # the leader's column is overwritten; avoid 0 / 0
        self.to_leader = np.repeat(to_leader[None, :], runs, axis=0)
        self.t1 = np.empty(self.shape)
        self.t2 = np.empty(self.shape)
        self.col = np.empty(runs)
        self.V_into = _cosine_into if isinstance(p.V, CosineOV) else _generic_into

    def accelerations(self, x: np.ndarray, v: np.ndarray, seen: np.ndarray, leader_velocity_next,
                      out: np.ndarray) -> None:
        """Write the commands of step j into ``out`` (runs, N); ``x``, ``v`` true, ``seen`` delivered."""
        p, V, t1, t2, col = self.p, self.p.V, self.t1, self.t2, self.col
        seen = np.ascontiguousarray(seen)
        if self.model == "povm":
            self._leader_gap(x, seen, t1)
        else:
            self._headway(x, seen, t1)
        self._leader_column(x, seen, t1, shift=0)
        self.V_into(V, t1)
        np.subtract(t1, v, out=t1)  # V(h) - v
        np.multiply(self.A, t1, out=out)  # a [V(h) - v]
        if self.two_terms:
            if self.model == "tovm":
                self._leader_gap(x, seen, t2)
            else:
                self._two_ahead(x, seen, t2)
            self.V_into(V, t2)
            np.subtract(t2, v, out=t2)
            np.multiply(self.B, t2, out=t2)
            np.add(out, t2, out=out)  # a [V(h) - v] + b [V(g) - v]
            if self.model == "tovm" and p.ring:
                np.multiply(self.A[:, -1], t1[:, -1], out=out[:, -1])  # the leader: (a + b) [V(h) - v]
        if not p.ring:
            # the open-road leader tracks the sinusoid: (v(j + 1) - v) / dt
            np.subtract(leader_velocity_next, v[:, -1], out=col)
            np.divide(col, p.dt, out=out[:, -1])

    def _headway(self, x, seen, out):
        """Followers: x_{i+1} (delivered) - x_i, as one shifted subtraction over the flat block."""
        xf, sf, of = x.reshape(-1), seen.reshape(-1), out.reshape(-1)
        np.subtract(sf[1:], xf[:-1], out=of[:-1])

    def _leader_gap(self, x, seen, out):
        """Followers: (x_N (delivered) - x_i) / (N - i)."""
        np.subtract(seen[:, -1:], x, out=out)
        np.divide(out, self.to_leader, out=out)

    def _two_ahead(self, x, seen, out):
        """F-OVM's second argument 0.5 (x_{i+2} - x_i), with ring wrap or the open road's extrapolation."""
        xf, sf, of = x.reshape(-1), seen.reshape(-1), out.reshape(-1)
        n = self.n
        if n > 2:
            np.subtract(sf[2:], xf[:-2], out=of[:-2])
        col = self.col
        if self.p.ring:
            np.add(seen[:, 0], self.p.ring_length, out=col)  # vehicle N-1's second ahead is vehicle 1
        else:
            np.multiply(2.0, seen[:, -1], out=col)  # one vehicle ahead: 2 x_N - x_{N-1}
            np.subtract(col, x[:, -2], out=col)
        np.subtract(col, x[:, -2], out=out[:, -2])
        self._leader_column(x, seen, out, shift=1)
        np.multiply(0.5, out, out=out)

    def _leader_column(self, x, seen, out, shift):
        """The ring leader's argument: x_{1 + shift} + L - x_N (0 on the open road, where it is unused)."""
        if self.p.ring:
            np.add(seen[:, shift], self.p.ring_length, out=self.col)
            np.subtract(self.col, x[:, -1], out=out[:, -1])
        else:
            out[:, -1] = 0.0


def _cosine_into(V: CosineOV, h: np.ndarray) -> None:
    """``h[...] = V(h)``, with exactly ``CosineOV.__call__``'s operations, without temporaries."""
    np.subtract(h, V.h_min, out=h)
    np.divide(h, V.h_max - V.h_min, out=h)
    np.clip(h, 0.0, 1.0, out=h)
    np.multiply(np.pi, h, out=h)
    np.cos(h, out=h)
    np.subtract(1.0, h, out=h)
    np.multiply(0.5 * V.v_max, h, out=h)


def _generic_into(V, h: np.ndarray) -> None:
    h[...] = V(h)


def find_collisions(position: np.ndarray, p: Platoon, block_elements: int = 1 << 17) -> list[tuple[int, int, int, float]]:
    """(run, step, vehicle, headway) wherever a headway first drops below the vehicle length.

    One entry per episode: a vehicle that stays too close is reported once until it recovers.
    Works through the history in blocks of steps that stay in cache (``block_elements`` values).
    """
    per_step = max(1, int(np.prod(position.shape[1:])))
    block = max(1, block_elements // per_step)
    out = []
    previous = None  # "below" at the last step of the block before
    h = np.empty((min(block, position.shape[0]),) + position.shape[1:])
    for first in range(0, position.shape[0], block):
        chunk = position[first:first + block]
        hb = h[:chunk.shape[0]]
        _headways_into(chunk, p.ring_length, hb)
        below = hb < p.vehicle_length  # NaN (open-road leader) compares False
        if below.any():
            starts = below.copy()
            starts[1:] &= ~below[:-1]
            if previous is not None:
                starts[0] &= ~previous
            for step, run, k in zip(*np.nonzero(starts)):
                out.append((int(run), first + int(step), int(k) + 1, float(hb[step, run, k])))
        previous = below[-1]
    out.sort(key=lambda c: (c[0], c[1], c[2]))
    return out


def _headways_into(position: np.ndarray, ring_length: float | None, out: np.ndarray) -> None:
    """``out[...] = platoon.headways(position, ring_length)``, the same values, computed as one
    contiguous shifted subtraction (the wrapped-around leader column is then overwritten)."""
    xf, hf = np.ascontiguousarray(position).reshape(-1), out.reshape(-1)
    np.subtract(xf[1:], xf[:-1], out=hf[:-1])
    if ring_length is None:
        out[..., -1] = np.nan
    else:
        np.subtract(position[..., 0] + ring_length, position[..., -1], out=out[..., -1])
