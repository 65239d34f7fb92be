"""A batch: runs that share their array shapes, the facts the step kernel needs of each, stacked.

Runs share a batch when :func:`batch_key` says so: the same vehicle count, steps, dt, road type,
vehicle length, V's form, and controller per vehicle. Everything else may differ per run: every
controller parameter, V's parameters, the initial perturbation, the leader's profile, the
channel (delay, jitter, loss, seed), the fault plan, the disturbances, the dynamics, the ring's
length. A fact that every run of the batch shares stays in the form a single run has (a float, an
(N,) array, one channel plan), which is what keeps a batch of identical runs as cheap as before;
a fact that differs gets a leading run axis. Each value is computed per run exactly as a run alone
computes it (the same operations on the same inputs), so every run of a batch has the bits of
that run done alone.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from platoon_ros.model.channel import ChannelPlan
from platoon_ros.model.errors import ScenarioError
from platoon_ros.model.faults import FaultPlan
from platoon_ros.model.optimal_velocity import OptimalVelocity, make_optimal_velocity
from platoon_ros.model.platoon import Platoon
from platoon_ros.model.platoon import channel_plan as channel_plan  # re-exported: the kernel's batching.*
from platoon_ros.model.platoon import disturbance_plan as disturbance_plan
from platoon_ros.model.platoon import initial_state as initial_state
from platoon_ros.model.spec import Scenario


def typed(s: Scenario | Mapping[str, Any]) -> Scenario:
    """A resolved scenario as a :class:`Scenario` (a mapping is converted once)."""
    return s if isinstance(s, Scenario) else Scenario.from_dict(s)


def batch_key(s: Scenario | Mapping[str, Any]) -> Hashable:
    """What runs must share to go into one batch: the facts that set the array shapes and the code
    path (N, steps, dt, road type, vehicle length, V's form, controller per vehicle)."""
    sc = typed(s)
    return (
        sc.vehicles.count,
        sc.steps,
        sc.simulation.dt,
        sc.road.type,
        sc.vehicles.length,
        sc.optimal_velocity.type,
        sc.leader.type,
        sc.world.engine,
        tuple(name for name, _ in _laws(sc).values()),
        # a controller schedule (model.schedule) sets the Fleet of each segment, parameters and all
        tuple((w.from_step, w.ids, w.model.type, tuple(sorted(w.model.params.items()))) for w in sc.vehicles.switches),
    )


def group(scenarios: Sequence[Scenario | Mapping[str, Any]]) -> list[list[int]]:
    """The indices of ``scenarios`` by batch, in order of first appearance."""
    out: dict[Hashable, list[int]] = {}
    for i, s in enumerate(scenarios):
        out.setdefault(batch_key(s), []).append(i)
    return list(out.values())


# --- one run's facts, from the typed scenario ----------------------------------------------------


def _laws(sc: Scenario) -> dict[int, tuple[str, Mapping[str, float]]]:
    """vehicle id -> (controller, its parameters): the scenario's model or the vehicle's override."""
    out = {vid: (sc.model.type, sc.model.params) for vid in range(1, sc.vehicles.count + 1)}
    for o in sc.vehicles.overrides:
        for vid in o.ids:
            out[vid] = (o.model.type, o.model.params)
    return out


# one run's start, channel and disturbances are ``model.platoon``'s (imported above): one definition
# for a run alone and a batch


def optimal_velocity(sc: Scenario) -> OptimalVelocity:
    return make_optimal_velocity(sc.optimal_velocity, sc.vehicles.length)


def platoon(sc: Scenario) -> Platoon:
    """The :class:`Platoon` of one run (as ``Platoon.from_scenario`` of its mapping)."""
    return Platoon.from_scenario(sc)


def fault_plan(sc: Scenario, base: ChannelPlan) -> FaultPlan:
    return FaultPlan.from_scenario(sc, base)


def dynamics_arrays(sc: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(tau, accel_max, decel_max), each (N,): the scenario's dynamics, then each override's."""
    n, d = sc.vehicles.count, sc.dynamics
    tau, up, down = np.full(n, float(d.tau)), np.full(n, float(d.accel_max)), np.full(n, float(d.decel_max))
    for o in sc.vehicles.overrides:
        idx = np.asarray(o.ids) - 1
        tau[idx], up[idx], down[idx] = o.dynamics.tau, o.dynamics.accel_max, o.dynamics.decel_max
    return tau, up, down


# --- the batch ------------------------------------------------------------------------------------


class Batch:
    """``runs`` runs: run r is ``scenarios[index[r]]``, with ``params`` (name -> (runs,) array)
    replacing its controller's parameters (the sensitivities of ``engine.simulate(s, a, b)``).

    ``shared(f)`` gives ``f`` of the first scenario when every scenario gives the same key,
    else None; ``stack(f)`` stacks ``f`` of each run along a new run axis (one computation per
    distinct scenario)."""

    def __init__(
        self,
        scenarios: Sequence[Scenario | Mapping[str, Any]],
        index: np.ndarray | None = None,
        params: Mapping[str, np.ndarray] | None = None,
    ):
        self.scenarios = [typed(s) for s in scenarios]
        if not self.scenarios:
            raise ScenarioError("a batch needs at least one scenario")
        keys = {batch_key(s) for s in self.scenarios}
        if len(keys) > 1:
            raise ScenarioError(
                "the scenarios of a batch must share N, steps, dt, road and vehicle type, V and controllers"
                " (engine.batch_key; engine.group splits them)"
            )
        self.index = np.arange(len(self.scenarios)) if index is None else np.asarray(index)
        self.runs = int(self.index.size)
        self.first = self.scenarios[0]
        self.n, self.steps, self.dt = self.first.vehicles.count, self.first.steps, self.first.simulation.dt
        self.ring = self.first.road.ring
        self.platoons = [platoon(s) for s in self.scenarios]
        self.extra = dict(params or {})

    def facts(self, key: Callable[[Scenario], Hashable], build: Callable[[Scenario], Any]) -> Facts:
        """``build`` of each scenario, computed once per distinct ``key``."""
        cache: dict[Hashable, int] = {}
        values: list[Any] = []
        which, firsts = [], []
        for s in self.scenarios:
            k = key(s)
            i = cache.get(k)
            if i is None:
                i = cache[k] = len(values)
                values.append(build(s))
                firsts.append(s)
            which.append(i)
        return Facts(values, None if len(values) == 1 else np.asarray(which)[self.index], firsts)

    def distinct(self, key: Callable[[Scenario], Hashable]) -> bool:
        """Whether the scenarios differ in ``key``."""
        first = key(self.first)
        return any(key(s) != first for s in self.scenarios[1:])

    def per_run(self, values: Sequence[Any]) -> list[Any]:
        """``values`` (one per scenario) for each run."""
        return [values[i] for i in self.index.tolist()]

    # --- the batched Platoon for the Fleet ---------------------------------------------------------
    def fleet_platoon(self) -> tuple[Platoon, dict[str, Any]]:
        """The Platoon the Fleet evaluates (V, ring length and overrides' parameters per run where
        they differ) and the main controller's parameters (name -> float or (runs,) array)."""
        p0 = self.platoons[0]
        params: dict[str, Any] = {}
        for name in p0.params or {}:
            params[name] = self._param([(p.params or {})[name] for p in self.platoons], name in ("a", "b"))
        params.update(self.extra)
        changes: dict[str, Any] = {"params": params}
        if self.distinct(lambda s: tuple(sorted(s.optimal_velocity.params.items()))):
            changes["V"] = _stacked_V([p.V for p in self.platoons], self.index)
        if self.ring and self.distinct(lambda s: s.road.length):
            changes["ring_length"] = np.asarray(self.per_run([p.ring_length for p in self.platoons]), dtype=float)
        if p0.overrides:
            changes["overrides"] = {
                vid: (name, {k: self._param([(p.overrides or {})[vid][1][k] for p in self.platoons]) for k in k0})
                for vid, (name, k0) in p0.overrides.items()
            }
        return replace(p0, **changes), params

    def _param(self, values: list[float], always_array: bool = False) -> Any:
        """One parameter over the runs: a float when all runs share it (as a run alone has it;
        a and b are arrays there too), else a (runs,) array."""
        if not always_array and all(v == values[0] for v in values[1:]):
            return values[0]
        return np.asarray(self.per_run([float(v) for v in values]), dtype=float)


class Facts:
    """One fact of a batch: its distinct ``values`` and, where there are several, ``which`` of
    them each run has ((runs,) indices; None when every run shares ``values[0]``)."""

    def __init__(self, values: list[Any], which: np.ndarray | None, scenarios: list[Scenario] | None = None):
        self.values, self.which = values, which
        self.scenarios = scenarios or []  # the scenario each value was built from

    @property
    def shared(self) -> bool:
        return self.which is None

    @property
    def first(self) -> Any:
        return self.values[0]

    def stack(self, get: Callable[[Any], Any] = lambda v: v, axis: int = 0) -> np.ndarray:
        """``get`` of each run's value, stacked along a run axis at ``axis``."""
        arr = np.stack([np.asarray(get(v)) for v in self.values], axis=axis)
        if self.which is None or (self.which.size == len(self.values) and np.all(np.diff(self.which) == 1)):
            return arr  # one value per run, in order: no second copy
        return arr.take(self.which, axis=axis)


# keys of the facts that the kernel computes once per distinct value
def channel_key(s: Scenario) -> Hashable:
    return (s.network, s.faults, s.safety)


def start_key(s: Scenario) -> Hashable:
    return (s.initial, tuple(sorted(s.optimal_velocity.params.items())), s.road, s.leader.v0)


def dynamics_key(s: Scenario) -> Hashable:
    return (s.dynamics, tuple((o.ids, o.dynamics) for o in s.vehicles.overrides))


def _stacked_V(Vs: list[OptimalVelocity], index: np.ndarray) -> OptimalVelocity:
    """One V whose parameters are (runs, 1) columns: V of each run, evaluated over its row."""
    cls = type(Vs[0])
    names = [f for f in cls.__dataclass_fields__]
    cols: dict[str, Any] = {
        f: np.asarray([getattr(Vs[i], f) for i in index.tolist()], dtype=float).reshape(-1, 1)
        for f in names
        if not all(getattr(v, f) == getattr(Vs[0], f) for v in Vs)
    }
    return replace(Vs[0], **cols)
