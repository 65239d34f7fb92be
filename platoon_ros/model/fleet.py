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
        # The ring leader: when its closure is the law itself (with its own parameters), it is one
        # more column of the law's evaluation, its parameters set per column; another law is
        # evaluated apart, over the leader's column alone.
        self.closure: tuple[Controller, dict[str, Any]] | None = None
        if p.ring:
            closure, ck = self.law.ring_closure(k)
            if type(closure) is type(self.law):
                self.k = k = {name: _with_last_column(k[name], ck[name], p.count) for name in k}
            else:
                self.closure = (closure, ck)
        self.fallback = self.law.fallback(k)
        to_leader = (self.n - np.arange(1, self.n + 1)).astype(float)
        to_leader[-1] = 1.0  # the leader's column is overwritten; avoid 0 / 0
        self.to_leader = to_leader
        self.V = array_V(p.V)
        shape = (runs, self.n)
        self.groups = [_Group(law, k, cols, p.ring, self.n) for law, k, cols in _override_groups(p)]
        needs = {src: set() for src in ("predecessor", "leader", "second_ahead")}
        laws = [self.law, *(c[0] for c in (self.closure, self.fallback) if c is not None)]
        for g in self.groups:
            laws += [g.law, *(c[0] for c in (g.closure, g.fallback) if c is not None)]
        for law in laws:
            for inp in law.inputs:
                needs[inp.source].update(inp.fields)
        self.needs = needs
        self._buffers = {(src, f): np.empty(shape) for src in ("predecessor", "second_ahead") for f in needs[src]}
        self._col = np.empty(runs)
        self._leader_buffers = {f: np.empty(shape) for f in needs["leader"]}
        # each role's controller state from the step before (0.0 at step 0): the followers' law over
        # every column, its fallback, the ring closure over the leader's column
        self.memory: dict[str, dict[str, Any]] = {
            "law": {m: np.zeros(shape) for m in self.law.memory},
            "fallback": {m: np.zeros(shape) for m in (self.fallback[0].memory if self.fallback else ())},
            "closure": {m: np.zeros((runs, 1)) for m in (self.closure[0].memory if self.closure else ())},
        }
        # The observations are built once and refreshed each step; a neighbour's field is filled on
        # first use in a step (most laws read gaps only, which come without copies: _ArrayObservation).
        self._step = 0
        self._filled: dict[tuple[str, str], int] = {}
        self._delivered: dict[str, np.ndarray] = {}
        self._x: np.ndarray = np.empty(0)
        self._out: np.ndarray | None = None
        self._leader = _LazyNeighbour(self, "leader", None)
        self._obs = _ArrayObservation(self, None)
        self._last_obs = _ArrayObservation(self, -1)

    @property
    def fields(self) -> frozenset[str]:
        """Every broadcast field some vehicle's law reads."""
        return frozenset(f for fs in self.needs.values() for f in fs) | {"position"}

    def _evaluate(self, role: str, law: Controller, k: dict[str, Any], obs: Observation) -> Any:
        if not law.memory:
            return law.acceleration(k, obs)
        obs.memory = self.memory.get(role) or {m: 0.0 for m in law.memory}  # (an override group's first step)
        u, new = law.acceleration(k, obs)
        self.memory[role] = {m: np.array(np.broadcast_to(new[m], np.shape(u)), dtype=float) for m in law.memory}
        return u

    def commands(
        self,
        x: np.ndarray,
        v: np.ndarray,
        delivered: dict[str, np.ndarray],
        degraded: np.ndarray | None,
        leader_velocity_next: np.ndarray | None,
        out: np.ndarray,
        own_acceleration: Any = 0.0,
        own_command: Any = 0.0,
    ) -> None:
        """Write every vehicle's command into ``out`` (runs, N). ``x``, ``v``: the true state;
        ``delivered``: field -> (runs, N) array of what each sender's broadcast says;
        ``own_acceleration``, ``own_command``: each vehicle's own of the step before."""
        p, obs = self.p, self._obs
        self._step += 1
        self._delivered, self._x = delivered, x
        obs.position, obs.velocity, obs.acceleration, obs.command = x, v, own_acceleration, own_command
        self._out = out
        u = self._evaluate("law", self.law, self.k, obs)
        self._out = None
        if u is not out:
            out[...] = u
        if degraded is not None and self.fallback is not None:  # followers with a stale trigger link
            law, k = self.fallback
            out[:, degraded] = self._evaluate("fallback", law, k, obs)[:, degraded]
        if p.ring:
            if self.closure is not None:
                law, k = self.closure
                last = self._last_obs
                last.position, last.velocity = x[:, -1:], v[:, -1:]  # its neighbours: views of the buffers
                last.acceleration, last.command = _last(own_acceleration), _last(own_command)
                out[:, -1:] = self._evaluate("closure", law, k, last)
        for g in self.groups:  # vehicles.overrides: each group over its own columns
            self._evaluate_group(g, x, v, own_acceleration, own_command, degraded, out)
        if not p.ring:
            np.subtract(leader_velocity_next, v[:, -1], out=out[:, -1])
            np.divide(out[:, -1], p.dt, out=out[:, -1])

    def _evaluate_group(
        self,
        g: _Group,
        x: np.ndarray,
        v: np.ndarray,
        own_acc: Any,
        own_cmd: Any,
        degraded: np.ndarray | None,
        out: np.ndarray,
    ) -> None:
        obs = self._sub_observation(g.cols, x, v, own_acc, own_cmd)
        out[:, g.cols] = self._evaluate(g.role, g.law, g.k, obs)
        if degraded is not None and g.fallback is not None and degraded[g.cols].any():
            law, k = g.fallback
            u = self._evaluate(g.role + ":fallback", law, k, obs)
            on = degraded[g.cols]
            out[:, g.cols[on]] = u[:, on]
        if g.closure is not None:  # the ring leader, by another law
            law, k = g.closure
            last = self._sub_observation(g.cols[-1:], x, v, own_acc, own_cmd)
            out[:, -1:] = self._evaluate(g.role + ":closure", law, k, last)

    def _sub_observation(
        self, cols: np.ndarray, x: np.ndarray, v: np.ndarray, own_acc: Any, own_cmd: Any
    ) -> Observation:
        """The observation of the vehicles ``cols`` (0-based) alone, from the full-width fields."""
        shape = x.shape

        def cut(a: Any) -> Any:
            return a[:, cols] if isinstance(a, np.ndarray) and a.ndim == 2 else a

        hood = {}
        for src in ("predecessor", "leader", "second_ahead"):
            got = {f: np.broadcast_to(self.field(src, f), shape)[:, cols] for f in self.needs[src]}
            hood[src] = Neighbour(**got)
        return Observation(
            position=x[:, cols],
            velocity=v[:, cols],
            vehicles_to_leader=self.to_leader[cols],
            V=self.V,
            ops=NUMPY_OPS,
            dt=self.p.dt,
            vehicle_length=self.p.vehicle_length,
            acceleration=cut(own_acc),
            command=cut(own_cmd),
            **hood,
        )

    def field(self, source: str, f: str) -> np.ndarray:
        """(runs, N): field ``f`` of every vehicle's ``source`` neighbour this step (filled once a step)."""
        if source == "leader":
            if f not in self.needs["leader"]:
                raise controllers.ControllerError(
                    f"{self.law.name}: reads leader.{f} without declaring it in its inputs"
                )
            return self._leader_field(f, self._delivered[f])
        buf = self._buffers.get((source, f))
        if buf is None:
            raise controllers.ControllerError(f"{self.law.name}: reads {source}.{f} without declaring it in its inputs")
        if self._filled.get((source, f)) != self._step:
            self._fill(source, 1 if source == "predecessor" else 2, f, buf)
            self._filled[(source, f)] = self._step
        return buf

    def _fill(self, source: str, shift: int, f: str, buf: np.ndarray) -> None:
        """The neighbour ``shift`` vehicles ahead of every vehicle, from the senders' broadcasts:
        wrapped around the ring at x + L, extrapolated on the open road (vehicle N-1's second ahead)."""
        n, ring, length, x = self.n, self.p.ring, self.p.ring_length, self._x
        seen = self._delivered[f]
        buf[:, :-shift] = seen[:, shift:]
        for col in range(n - shift, n):
            sender = col + shift - n  # the vehicle ahead across the ring's closure
            if ring:
                if f == "position":
                    np.add(seen[:, sender], length, out=buf[:, col])
                else:
                    buf[:, col] = seen[:, sender]
            elif col == n - 2:  # open road, shift 2: vehicle N-1 sees x_N + (x_N - x_{N-1}), moving at v_N
                if f == "position":
                    np.multiply(2.0, seen[:, -1], out=buf[:, col])
                    np.subtract(buf[:, col], x[:, -2], out=buf[:, col])
                else:
                    buf[:, col] = seen[:, -1]
            else:  # the open-road leader's own column: prescribed, never read
                buf[:, col] = seen[:, -1]

    def _leader_field(self, f: str, seen: np.ndarray) -> np.ndarray:
        """Every vehicle's leader: vehicle N, and for the ring leader itself vehicle 1 (at x_1 + L)."""
        if not self.p.ring:
            return seen[:, -1:]
        buf = self._leader_buffers[f]
        if self._filled.get(("leader", f)) == self._step:
            return buf
        self._filled[("leader", f)] = self._step
        buf[...] = seen[:, -1:]
        if f == "position":
            np.add(seen[:, 0], self.p.ring_length, out=buf[:, -1])
        else:
            buf[:, -1] = seen[:, 0]
        return buf

    def leader_field(self, source: str, f: str) -> np.ndarray:
        """(runs, 1): field ``f`` of the ring leader's ``source`` neighbour (vehicle 1 or 2, at x + L)."""
        seen = self._delivered[f][:, (1 if source == "second_ahead" else 0) :][:, :1]
        return seen + self.p.ring_length if f == "position" else seen

    def _fresh(self) -> np.ndarray:
        """A fresh (runs, N) array for a law's intermediate value: the first one of the law's
        evaluation is the output row itself, so a law written in place needs no final copy."""
        out, self._out = self._out, None
        return np.empty_like(self._x) if out is None else out

    def gap(self, shift: int) -> np.ndarray:
        """x_{i+shift} (delivered) - x_i for every vehicle, fresh: one shifted subtraction over the
        contiguous block (each row's last columns then get the ring's wrap or the open road's rule)."""
        x, seen = self._x, self._delivered["position"]
        out = self._fresh()
        xf, sf, of = x.reshape(-1), np.ascontiguousarray(seen).reshape(-1), out.reshape(-1)
        np.subtract(sf[shift:], xf[:-shift], out=of[:-shift])
        n, col = self.n, self._col
        for c in range(n - shift, n):
            sender = c + shift - n
            if self.p.ring:
                np.add(seen[:, sender], self.p.ring_length, out=col)
                np.subtract(col, x[:, c], out=out[:, c])
            elif c == n - 2:
                np.multiply(2.0, seen[:, -1], out=col)
                np.subtract(col, x[:, -2], out=col)
                np.subtract(col, x[:, -2], out=out[:, c])
            else:
                out[:, c] = 0.0
        return out


class _LazyNeighbour:
    """A neighbour whose fields the Fleet fills on first use (``column``: -1 for the last vehicle only)."""

    def __init__(self, fleet: Fleet, source: str, column: int | None):
        self._fleet, self._source, self._column = fleet, source, column

    def _get(self, f: str) -> np.ndarray:
        if self._column is None:
            return self._fleet.field(self._source, f)
        return self._fleet.leader_field(self._source, f)

    position = property(lambda self: self._get("position"))
    velocity = property(lambda self: self._get("velocity"))
    acceleration = property(lambda self: self._get("acceleration"))
    command = property(lambda self: self._get("command"))


class _ArrayObservation(Observation):
    """The engine's observation of every vehicle (``column`` None) or of the ring leader alone (-1)."""

    def __init__(self, fleet: Fleet, column: int | None):
        p, last = fleet.p, column is not None
        super().__init__(
            position=None,
            velocity=None,
            V=fleet.V,
            ops=NUMPY_OPS,
            dt=p.dt,
            vehicle_length=p.vehicle_length,
            vehicles_to_leader=fleet.to_leader[-1:] if last else fleet.to_leader,
            predecessor=_LazyNeighbour(fleet, "predecessor", column),  # type: ignore[arg-type]
            leader=fleet._leader if not last else _LazyNeighbour(fleet, "leader", -1),  # type: ignore[arg-type]
            second_ahead=_LazyNeighbour(fleet, "second_ahead", column),
        )  # type: ignore[arg-type]
        self._fleet, self._last = fleet, last

    def headway(self) -> Any:
        return super().headway() if self._last else self._fleet.gap(1)

    def second_gap(self) -> Any:
        return super().second_gap() if self._last else self._fleet.gap(2)

    def leader_gap(self) -> Any:
        if self._last:
            return super().leader_gap()
        fleet = self._fleet
        seen, x = fleet._delivered["position"], self.position
        out = np.subtract(seen[:, -1:], x, out=fleet._fresh())
        if fleet.p.ring:  # the ring leader's leader is vehicle 1, at x_1 + L
            np.add(seen[:, 0], fleet.p.ring_length, out=fleet._col)
            np.subtract(fleet._col, x[:, -1], out=out[:, -1])
        return out


class _Group:
    """Vehicles of ``vehicles.overrides`` that run one controller with one set of parameters."""

    def __init__(self, law: Controller, k: dict[str, Any], cols: np.ndarray, ring: bool, n: int):
        self.law, self.cols = law, cols
        self.role = f"group:{law.name}:{cols[0]}"
        self.closure: tuple[Controller, dict[str, Any]] | None = None
        has_leader = ring and cols[-1] == n - 1
        self.followers = cols != n - 1
        if has_leader:
            closure, ck = law.ring_closure(k)
            if type(closure) is type(law):
                k = {name: _with_last_column(k[name], ck[name], len(cols)) for name in k}
            else:
                self.closure = (closure, ck)
        self.k = k
        self.fallback = law.fallback(k)


def _override_groups(p: Platoon) -> list[tuple[Controller, dict[str, Any], np.ndarray]]:
    by_law: dict[tuple[str, tuple[tuple[str, float], ...]], list[int]] = {}
    for vid, (name, params) in sorted((p.overrides or {}).items()):
        by_law.setdefault((name, tuple(sorted(params.items()))), []).append(vid - 1)
    return [(controllers.get(name), dict(params), np.array(cols)) for (name, params), cols in by_law.items()]


def _column(value: Any) -> Any:
    arr = np.asarray(value, dtype=float)
    return float(arr) if arr.ndim == 0 else arr.reshape(-1, 1)


def _with_last_column(value: Any, last: Any, n: int) -> Any:
    """A parameter whose last column (the ring leader's) takes the closure's value."""
    if last is value:
        return value
    out = np.array(np.broadcast_to(value, np.broadcast_shapes(np.shape(value), (1, n))), dtype=float)
    out[..., -1] = np.asarray(last, dtype=float).reshape(-1) if np.ndim(last) else last
    return out


def _last(a: Any) -> Any:
    return a[:, -1:] if isinstance(a, np.ndarray) else a
