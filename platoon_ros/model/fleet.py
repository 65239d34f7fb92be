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

from typing import Any, cast

import numpy as np

from platoon_ros.model import controllers
from platoon_ros.model.controllers.base import Controller, Neighbour, Observation, Ops
from platoon_ros.model.fleet_groups import Group, column, last_column, override_groups, with_last_column
from platoon_ros.model.numpy_ops import NUMPY_OPS, array_V
from platoon_ros.model.platoon import Platoon

__all__ = ["NUMPY_OPS", "Fleet", "array_V"]

# numpy's overloaded ``where`` is no match for the protocol's one signature; the object is the same
_OPS = cast(Ops, NUMPY_OPS)


class Fleet:
    """The controllers of one batch: ``params`` maps each parameter to a (runs,) array or a float."""

    def __init__(self, p: Platoon, params: dict[str, Any], runs: int):
        self.p, self.n, self.runs = p, p.count, runs
        self.law = controllers.get(p.model)
        k = {name: column(value) for name, value in params.items()}
        self.k = k
        # The ring leader: when its closure is the law itself (with its own parameters), it is one
        # more column of the law's evaluation, its parameters set per column; another law is
        # evaluated apart, over the leader's column alone.
        self.closure: tuple[Controller, dict[str, Any]] | None = None
        if p.ring:
            closure, ck = self.law.ring_closure(k)
            if type(closure) is type(self.law):
                self.k = k = {name: with_last_column(k[name], ck[name], p.count) for name in k}
            else:
                self.closure = (closure, ck)
        self.fallback = self.law.fallback(k)
        to_leader = (self.n - np.arange(1, self.n + 1)).astype(float)
        to_leader[-1] = 1.0  # the leader's column is overwritten; avoid 0 / 0
        self.to_leader = to_leader
        self.V = array_V(p.V)
        # the ring's length as a (runs, 1) column where it differs between runs
        ring_length: Any = p.ring_length  # a float, or (runs,) where it differs between runs; None: open road
        self._ring_column = np.reshape(ring_length, (-1, 1)) if np.ndim(ring_length) else ring_length
        self._ring, self._ring_length = p.ring, ring_length
        shape = (runs, self.n)
        self.groups = [Group(law, k, cols, p.ring, self.n) for law, k, cols in override_groups(p, runs)]
        needs: dict[str, set[str]] = {src: set() for src in ("predecessor", "leader", "second_ahead")}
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
        self._pool: list[np.ndarray] = []  # the step's intermediates after the first (see _fresh)
        self._pooled = 0
        self._flat_step, self._xf, self._sf = -1, np.empty(0), np.empty(0)
        self._leader = _LazyNeighbour(self, "leader", None)
        self._obs = _ArrayObservation(self, None)
        self._last_obs = _ArrayObservation(self, -1)

    def release(self) -> None:
        """Drop the references to the kernel's histories once a run is done (the observations
        refer back to the Fleet, so only the garbage collector would free them otherwise)."""
        self._delivered, self._x, self._out = {}, np.empty(0), None
        self._flat_step, self._xf, self._sf = -1, np.empty(0), np.empty(0)
        for o in (self._obs, self._last_obs):
            o.position = o.velocity = None
            o.acceleration = o.command = 0.0

    @property
    def fields(self) -> frozenset[str]:
        """Every broadcast field some vehicle's law reads."""
        return frozenset(f for fs in self.needs.values() for f in fs) | {"position"}

    def _evaluate(self, role: str, law: Controller, k: dict[str, Any], obs: Observation, rows: Any = True) -> Any:
        """The law's commands; its memory moves on in the runs ``rows`` (a (runs,) mask, or all)."""
        if not law.memory:
            return law.acceleration(k, obs)
        obs.memory = self.memory.get(role) or {m: 0.0 for m in law.memory}  # (an override group's first step)
        u, new = law.acceleration(k, obs)
        new = {m: np.array(np.broadcast_to(new[m], np.shape(u)), dtype=float) for m in law.memory}
        if rows is not True:  # the runs whose fallback did not act keep their memory
            old = self.memory.get(role, {})
            for m in law.memory:
                new[m][~rows] = np.broadcast_to(old.get(m, 0.0), np.shape(u))[~rows]
        self.memory[role] = new
        return u

    def commands(
        self,
        x: np.ndarray,
        v: np.ndarray,
        delivered: dict[str, np.ndarray],
        degraded: np.ndarray | None,
        leader_velocity_next: Any,
        out: np.ndarray,
        own_acceleration: Any = 0.0,
        own_command: Any = 0.0,
    ) -> None:
        """Write every vehicle's command into ``out`` (runs, N). ``x``, ``v``: the true state;
        ``delivered``: field -> (runs, N) array of what each sender's broadcast says; ``degraded``:
        the followers running their fallback ((N,) bool for every run, (runs, N) per run, or None);
        ``own_acceleration``, ``own_command``: each vehicle's own of the step before."""
        obs = self._obs
        self._step += 1
        self._pooled = 0
        self._delivered, self._x = delivered, x
        obs.position, obs.velocity, obs.acceleration, obs.command = x, v, own_acceleration, own_command
        self._out = out
        law = self.law
        u = self._evaluate("law", law, self.k, obs) if law.memory else law.acceleration(self.k, obs)
        self._out = None
        if u is not out:
            out[...] = u
        if degraded is not None and self.fallback is not None:  # followers with a stale trigger link
            law, k = self.fallback
            if degraded.ndim == 1:
                out[:, degraded] = self._evaluate("fallback", law, k, obs)[:, degraded]
            else:  # (runs, N): the runs' fault plans differ; a run's fallback acts where one of its vehicles degrades
                u = self._evaluate("fallback", law, k, obs, degraded.any(axis=1))
                out[degraded] = np.broadcast_to(u, out.shape)[degraded]
        if self._ring:
            if self.closure is not None:
                law, k = self.closure
                last = self._last_obs
                last.position, last.velocity = x[:, -1:], v[:, -1:]  # its neighbours: views of the buffers
                last.acceleration, last.command = last_column(own_acceleration), last_column(own_command)
                out[:, -1:] = self._evaluate("closure", law, k, last)
        for g in self.groups:  # vehicles.overrides: each group over its own columns
            self._evaluate_group(g, x, v, own_acceleration, own_command, degraded, out)
        if not self._ring:  # the open-road leader tracks its prescribed velocity
            leader_out = out[:, -1]
            np.subtract(leader_velocity_next, v[:, -1], out=leader_out)
            np.divide(leader_out, self.p.dt, out=leader_out)

    def _evaluate_group(
        self, g: Group, x: np.ndarray, v: np.ndarray, own_acc: Any, own_cmd: Any, degraded: Any, out: np.ndarray
    ) -> None:
        obs = self._sub_observation(g.cols, x, v, own_acc, own_cmd)
        out[:, g.cols] = self._evaluate(g.role, g.law, g.k, obs)
        if degraded is not None and g.fallback is not None:
            on = degraded[..., g.cols]
            if degraded.ndim == 1 and on.any():
                u = self._evaluate(g.role + ":fallback", g.fallback[0], g.fallback[1], obs)
                out[:, g.cols[on]] = u[:, on]
            elif degraded.ndim == 2:
                rows = on.any(axis=1)
                if rows.any():
                    u = self._evaluate(g.role + ":fallback", g.fallback[0], g.fallback[1], obs, rows)
                    out[:, g.cols] = np.where(on, u, out[:, g.cols])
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

        def neighbour(src: str) -> Neighbour:
            return Neighbour(**{f: np.broadcast_to(self.field(src, f), shape)[:, cols] for f in self.needs[src]})

        return Observation(
            position=x[:, cols],
            velocity=v[:, cols],
            vehicles_to_leader=self.to_leader[cols],
            V=self.V,
            ops=_OPS,
            dt=self.p.dt,
            vehicle_length=self.p.vehicle_length,
            acceleration=cut(own_acc),
            command=cut(own_cmd),
            predecessor=neighbour("predecessor"),
            leader=neighbour("leader"),
            second_ahead=neighbour("second_ahead"),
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
        n, ring, length, x = self.n, self.p.ring, self._ring_length, self._x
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
            np.add(seen[:, 0], self._ring_length, out=buf[:, -1])
        else:
            buf[:, -1] = seen[:, 0]
        return buf

    def leader_field(self, source: str, f: str) -> np.ndarray:
        """(runs, 1): field ``f`` of the ring leader's ``source`` neighbour (vehicle 1 or 2, at x + L)."""
        seen = self._delivered[f][:, (1 if source == "second_ahead" else 0) :][:, :1]
        return seen + self._ring_column if f == "position" else seen

    def _fresh(self) -> np.ndarray:
        """A fresh (runs, N) array for a law's intermediate value: the first one of the law's
        evaluation is the output row itself, so a law written in place needs no final copy."""
        out, self._out = self._out, None
        if out is not None:
            return out
        # the others from a pool that each step reuses: nothing keeps an intermediate past its step
        # (commands are copied into the history, memory is copied by _evaluate)
        i, pool = self._pooled, self._pool
        self._pooled = i + 1
        if i == len(pool):
            pool.append(np.empty_like(self._x))
        return pool[i]

    def gap(self, shift: int) -> np.ndarray:
        """x_{i+shift} (delivered) - x_i for every vehicle, fresh: one shifted subtraction over the
        contiguous block (each row's last columns then get the ring's wrap or the open road's rule)."""
        x, seen = self._x, self._delivered["position"]
        out = self._fresh()
        if self._flat_step != self._step:  # the step's flat views, shared by its gaps
            self._flat_step, self._xf = self._step, x.reshape(-1)
            self._sf = np.ascontiguousarray(seen).reshape(-1)
        xf, sf = self._xf, self._sf
        np.subtract(sf[shift:], xf[:-shift], out=out.reshape(-1)[:-shift])
        n, col = self.n, self._col
        for c in range(n - shift, n):
            sender = c + shift - n
            if self._ring:
                np.add(seen[:, sender], self._ring_length, out=col)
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
            ops=_OPS,
            dt=p.dt,
            vehicle_length=p.vehicle_length,
            vehicles_to_leader=fleet.to_leader[-1:] if last else fleet.to_leader,
            predecessor=_LazyNeighbour(fleet, "predecessor", column),  # type: ignore[arg-type]
            leader=fleet._leader if not last else _LazyNeighbour(fleet, "leader", -1),  # type: ignore[arg-type]
            second_ahead=_LazyNeighbour(fleet, "second_ahead", column),  # type: ignore[arg-type]
        )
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
        if fleet._ring:  # the ring leader's leader is vehicle 1, at x_1 + L
            col = fleet._col
            np.add(seen[:, 0], fleet._ring_length, out=col)
            np.subtract(col, x[:, -1], out=out[:, -1])
        return out
