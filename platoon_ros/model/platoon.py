"""A resolved scenario turned into the objects the math needs, shared by every engine."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from platoon_ros.model.channel import ChannelPlan, LinkImpairment
from platoon_ros.model.disturbances import DisturbancePlan
from platoon_ros.model.optimal_velocity import OptimalVelocity, make_optimal_velocity
from platoon_ros.model.spec import Leader, Link, Scenario


@dataclass(frozen=True)
class Platoon:
    """The fixed facts of a run: who drives how, on which road, with which V."""

    model: str
    a: float
    b: float
    count: int
    vehicle_length: float
    ring_length: float | None  # None on the open road
    V: OptimalVelocity
    dt: float
    steps: int
    leader: Leader
    params: Mapping[str, float] | None = None  # every parameter of the controller (a, b: the paper laws')
    # vehicles that run another controller (vehicles.overrides): id -> (controller, its parameters)
    overrides: Mapping[int, tuple[str, Mapping[str, float]]] | None = None
    # vehicles.overrides with a from_time (model.schedule): (step, vehicle id, controller, its parameters)
    # in order of step; ``overrides`` is the configuration at step 0
    switches: tuple[tuple[int, int, str, Mapping[str, float]], ...] | None = None

    @property
    def ring(self) -> bool:
        return self.ring_length is not None

    @classmethod
    def from_scenario(cls, s: Scenario) -> Platoon:
        params = dict(s.model.params)
        return cls(
            model=s.model.type,
            a=params.get("a", 0.0),
            b=params.get("b", 0.0),
            params=params,
            overrides={vid: law for vid, law in laws_of(s).items() if vid in _overridden(s)} or None,
            switches=tuple(
                (w.from_step, vid, w.model.type, dict(w.model.params)) for w in s.vehicles.switches for vid in w.ids
            )
            or None,
            count=s.vehicles.count,
            vehicle_length=s.vehicles.length,
            ring_length=s.road.length if s.road.ring else None,
            V=make_optimal_velocity(s.optimal_velocity, s.vehicles.length),
            dt=s.simulation.dt,
            steps=s.steps,
            leader=s.leader,
        )


def _overridden(s: Scenario) -> set[int]:
    return {vid for o in s.vehicles.overrides for vid in o.ids}


def laws_of(s: Scenario) -> dict[int, tuple[str, dict[str, float]]]:
    """vehicle id -> (controller, its parameters), for every vehicle of a resolved scenario at step 0
    (the scenario's ``model``, or the vehicle's ``vehicles.overrides`` entry; later switches:
    ``model.schedule``)."""
    out = {vid: (s.model.type, dict(s.model.params)) for vid in range(1, s.vehicles.count + 1)}
    for o in s.vehicles.overrides:
        for vid in o.ids:
            out[vid] = (o.model.type, dict(o.model.params))
    return out


def initial_state(s: Scenario, V: OptimalVelocity | None = None) -> tuple[np.ndarray, np.ndarray]:
    """x_i(0) = h i + r_i, v_i(0) = V(h) + r'_i, r and r' uniform on the perturbation ranges.

    r is drawn first (all N), then r', from numpy's default_rng(seed). On the open road the
    leader's v(0) is the sinusoid's v0 + A sin(0) = v0. ``V``: the scenario's, if already built.
    """
    n = s.vehicles.count
    if V is None:
        V = make_optimal_velocity(s.optimal_velocity, s.vehicles.length)
    h = s.initial.headway
    pert = s.initial.perturbation
    rng = np.random.default_rng(pert.seed)
    r = rng.uniform(pert.position[0], pert.position[1], n)
    rv = rng.uniform(pert.velocity[0], pert.velocity[1], n)
    ids = np.arange(1, n + 1)
    x = h * ids + r
    v = float(V(h)) + rv
    if not s.road.ring:
        v[-1] = s.leader.v0
    return x, v


def channel_plan(s: Scenario) -> ChannelPlan:
    net = s.network
    return ChannelPlan(
        s.vehicles.count, s.steps, s.simulation.dt, _impairment(net.leader), _impairment(net.predecessor), net.seed
    )


def _impairment(link: Link) -> LinkImpairment:
    return LinkImpairment(delay=link.delay, jitter=link.jitter, loss=link.loss)


def disturbance_plan(s: Scenario) -> DisturbancePlan:
    return DisturbancePlan(s.disturbances, s.vehicles.count, s.steps, s.simulation.dt)


def headways(position: np.ndarray, ring_length: float | None) -> np.ndarray:
    """h_i = x_{i+1} - x_i along the last axis; the ring leader's is x_1 + L - x_N, the open one's NaN."""
    h = np.empty_like(position)
    h[..., :-1] = position[..., 1:] - position[..., :-1]
    h[..., -1] = position[..., 0] + ring_length - position[..., -1] if ring_length is not None else np.nan
    return h
