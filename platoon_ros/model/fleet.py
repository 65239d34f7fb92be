"""Who drives how: every vehicle's controller, and their commands for a batch of runs at once.

:class:`Fleet` is the vectorised acceleration source of the step kernel (the in-process
engine's). It turns what the channel delivers from every sender into each vehicle's
:class:`~platoon_ros.model.controllers.base.Observation` (its predecessor, the leader, the
second vehicle ahead, with the ring's wrap and the open road's extrapolation) and evaluates
each controller once over all (runs, vehicles) columns:

- followers 1..N-1 run the scenario's controller (its ``fallback`` while the leader's
  broadcast is stale, as the fault plan says);
- the ring leader runs the controller's ``ring_closure``, following vehicle 1 at x_1 + L;
- the open-road leader tracks its prescribed velocity: (v(j + 1) - v_j) / dt.

The vehicle node evaluates the same controllers on one vehicle's floats
(:func:`platoon_ros.model.vehicle.command`).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from platoon_ros.model import controllers
from platoon_ros.model.controllers.base import Controller, Neighbour, Observation
from platoon_ros.model.platoon import Platoon


class _NumpyOps:
    maximum = staticmethod(np.maximum)
    minimum = staticmethod(np.minimum)
    sqrt = staticmethod(np.sqrt)
    exp = staticmethod(np.exp)
    where = staticmethod(np.where)
    power = staticmethod(np.power)


NUMPY_OPS = _NumpyOps()


def array_V(V: Any):
    """V for the kernel's arrays: in place on its (fresh) argument where V offers it."""
    inplace = getattr(V, "inplace", None)
    return inplace if inplace is not None else V


class Fleet:
    """The controllers of one batch: ``params`` maps each parameter to a (runs,) array or a float."""

    def __init__(self, p: Platoon, params: dict[str, Any], runs: int):
        self.p, self.n, self.runs = p, p.count, runs
        self.law = controllers.get(p.model)
        k = {name: _column(value) for name, value in params.items()}
        self.k = k
        self.closure: tuple[Controller, dict[str, Any]] | None = None
        if p.ring:
            closure, ck = self.law.ring_closure(k)
            if closure.name != self.law.name or any(ck[name] is not k.get(name) for name in ck):
                self.closure = (closure, ck)
        self.fallback = self.law.fallback(k)
        to_leader = (self.n - np.arange(1, self.n + 1)).astype(float)
        to_leader[-1] = 1.0  # the leader's column is overwritten; avoid 0 / 0
        self.to_leader = to_leader
        self.V = array_V(p.V)
        shape = (runs, self.n)
        needs = {src: set() for src in ("predecessor", "leader", "second_ahead")}
        for law in (self.law, *(c[0] for c in (self.closure, self.fallback) if c is not None)):
            for inp in law.inputs:
                needs[inp.source].update(inp.fields)
        self.needs = needs
        self._buffers = {(src, f): np.empty(shape) for src in ("predecessor", "second_ahead") for f in needs[src]}
        # each role's controller state from the step before (0.0 at step 0): the followers' law over
        # every column, its fallback, the ring closure over the leader's column
        self.memory: dict[str, dict[str, Any]] = {
            "law": {m: np.zeros(shape) for m in self.law.memory},
            "fallback": {m: np.zeros(shape) for m in (self.fallback[0].memory if self.fallback else ())},
            "closure": {m: np.zeros((runs, 1)) for m in (self.closure[0].memory if self.closure else ())},
        }

    @property
    def fields(self) -> frozenset[str]:
        """Every broadcast field some vehicle's law reads."""
        return frozenset(f for fs in self.needs.values() for f in fs) | {"position"}

    def _evaluate(self, role: str, law: Controller, k: dict[str, Any], obs: Observation) -> Any:
        if not law.memory:
            return law.acceleration(k, obs)
        obs.memory = self.memory[role]
        u, new = law.acceleration(k, obs)
        self.memory[role] = {m: np.array(np.broadcast_to(new[m], np.shape(u)), dtype=float) for m in law.memory}
        return u

    def commands(self, x: np.ndarray, v: np.ndarray, delivered: dict[str, np.ndarray], degraded: bool,
                 leader_velocity_next: np.ndarray | None, out: np.ndarray, own_acceleration: Any = 0.0,
                 own_command: Any = 0.0) -> None:
        """Write every vehicle's command into ``out`` (runs, N). ``x``, ``v``: the true state;
        ``delivered``: field -> (runs, N) array of what each sender's broadcast says;
        ``own_acceleration``, ``own_command``: each vehicle's own of the step before."""
        p = self.p
        obs = Observation(position=x, velocity=v, vehicles_to_leader=self.to_leader, V=self.V, ops=NUMPY_OPS,
                          dt=p.dt, vehicle_length=p.vehicle_length,
                          predecessor=self._neighbour("predecessor", x, delivered),
                          leader=Neighbour(**{f: delivered[f][:, -1:] for f in self.needs["leader"]}),
                          second_ahead=self._neighbour("second_ahead", x, delivered),
                          acceleration=own_acceleration, command=own_command)
        out[...] = self._evaluate("law", self.law, self.k, obs)
        if degraded and self.fallback is not None:  # followers while the leader is stale
            law, k = self.fallback
            out[:, :-1] = self._evaluate("fallback", law, k, obs)[:, :-1]
        if p.ring:
            if self.closure is not None:
                law, k = self.closure
                out[:, -1:] = self._evaluate("closure", law, k, _last_column(obs))
        else:
            np.subtract(leader_velocity_next, v[:, -1], out=out[:, -1])
            np.divide(out[:, -1], p.dt, out=out[:, -1])

    def _neighbour(self, source: str, x: np.ndarray, delivered: dict[str, np.ndarray]) -> Neighbour:
        fields = self.needs[source]
        if not fields:
            return Neighbour()
        ring, length = self.p.ring, self.p.ring_length
        got: dict[str, np.ndarray] = {}
        for f in fields:
            seen, buf = delivered[f], self._buffers[(source, f)]
            shift = 1 if source == "predecessor" else 2
            buf[:, :-shift] = seen[:, shift:]
            wrapped = [(self.n - 1, 0)] if shift == 1 else [(self.n - 2, 0), (self.n - 1, 1)]
            for col, sender in wrapped:
                if col < 0:
                    continue
                if ring:
                    np.add(seen[:, sender], length, out=buf[:, col]) if f == "position" else \
                        np.copyto(buf[:, col], seen[:, sender])
                elif col == self.n - 2 and shift == 2:
                    # open road: vehicle N-1 has one vehicle ahead; it sees x_N + (x_N - x_{N-1})
                    if f == "position":
                        np.multiply(2.0, seen[:, -1], out=buf[:, col])
                        np.subtract(buf[:, col], x[:, -2], out=buf[:, col])
                    else:
                        np.copyto(buf[:, col], seen[:, -1])
                else:  # the open-road leader's own column: prescribed, never read
                    np.copyto(buf[:, col], seen[:, -1])
            got[f] = buf
        return Neighbour(**got)


def _column(value: Any) -> Any:
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.reshape(-1, 1)


def _last_column(obs: Observation) -> Observation:
    def cut(a: Any) -> Any:
        return a[:, -1:] if isinstance(a, np.ndarray) and a.ndim == 2 and a.shape[1] > 1 else a

    def nb(n: Neighbour) -> Neighbour:
        return Neighbour(cut(n.position), cut(n.velocity), cut(n.acceleration), cut(n.command))

    return Observation(position=cut(obs.position), velocity=cut(obs.velocity),
                       vehicles_to_leader=obs.vehicles_to_leader[-1:], V=obs.V, ops=obs.ops, dt=obs.dt,
                       vehicle_length=obs.vehicle_length, predecessor=nb(obs.predecessor), leader=nb(obs.leader),
                       second_ahead=nb(obs.second_ahead), acceleration=cut(obs.acceleration),
                       command=cut(obs.command))
