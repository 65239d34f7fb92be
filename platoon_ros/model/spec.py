"""The typed scenario: what a validated scenario file says, as a tree of frozen dataclasses.

``platoon_ros.scenario`` validates a YAML file once, at the edge, and returns a
:class:`Scenario`; everything downstream reads its fields, never raw keys. ``to_dict()``
gives the resolved mapping (every default filled in) that a bag stores on ``/world/scenario``;
``Scenario.from_dict`` reads such a mapping back (it must already be valid).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any


def steps_of(scenario: Mapping[str, Any]) -> int:
    """Number of integration steps of a resolved scenario; a run publishes steps + 1 states (0..steps)."""
    sim = scenario["simulation"]
    return int(round(sim["duration"] / sim["dt"]))


@dataclass(frozen=True)
class Road:
    type: str  # "ring" | "open" | "sumo"
    length: float | None  # the ring's circumference (m); None on the open road
    net: str | None = None  # type sumo: the .net.xml (absolute once resolved)
    route: tuple[str, ...] | None = None  # type sumo: the platoon's edges
    lane: int | None = None  # type sumo: road.lanes' alias, None once resolved
    lanes: tuple[int, ...] | None = None  # type sumo: the platoon's lanes (it drives in the first; 0: rightmost)

    @property
    def ring(self) -> bool:
        return self.type == "ring"


@dataclass(frozen=True)
class World:
    """What advances the state (``platoon_ros.sumo``, docs/guide/sumo.md)."""

    engine: str = "internal"  # "internal" | "sumo"
    seed: int | None = None  # SUMO's --seed (derived: initial.perturbation.seed)
    traffic_flow: float = 0.0  # veh/h of background traffic
    cut_in_policy: str = "fallback"  # "fallback" | "keep"
    gui: bool = False


@dataclass(frozen=True)
class Model:
    """``type`` names a registered controller; ``params`` holds every parameter it declares."""

    type: str
    params: Mapping[str, float]

    def __getitem__(self, name: str) -> float:
        return self.params[name]


@dataclass(frozen=True)
class Dynamics:
    """Each vehicle's actuator (model.kernel.Dynamics): clip to [-decel_max, accel_max], then lag tau."""

    tau: float = 0.0
    accel_max: float = float("inf")
    decel_max: float = float("inf")


@dataclass(frozen=True)
class Override:
    """Vehicles that run their own controller and dynamics (``vehicles.overrides``)."""

    ids: tuple[int, ...]
    model: Model
    dynamics: Dynamics

    def to_dict(self) -> dict[str, Any]:
        d = self.dynamics
        return {
            "ids": list(self.ids),
            "model": {"type": self.model.type, **self.model.params},
            "dynamics": {"tau": d.tau, "accel_max": d.accel_max, "decel_max": d.decel_max},
        }


@dataclass(frozen=True)
class Switch:
    """Vehicles that switch to another controller at a time (``vehicles.overrides`` with a
    ``from_time`` whose step is > 0): from step ``from_step`` (the first step at or after
    ``from_time``) they run ``model``; their dynamics do not change (model.schedule)."""

    ids: tuple[int, ...]
    model: Model
    from_time: float
    from_step: int

    def to_dict(self) -> dict[str, Any]:
        return {
            "ids": list(self.ids),
            "model": {"type": self.model.type, **self.model.params},
            "from_time": self.from_time,
        }


def from_step(from_time: float, dt: float) -> int:
    """The step a ``from_time`` takes effect at: the first step at or after it (1e-9 steps of slack
    for round-off, so 300.0 s at dt 0.1 is step 3000)."""
    return max(0, math.ceil(from_time / dt - 1e-9))


@dataclass(frozen=True)
class Vehicles:
    count: int
    length: float
    overrides: tuple[Override, ...] = ()  # the configuration from step 0
    switches: tuple[Switch, ...] = ()  # later switches, in order of from_step (model.schedule)


@dataclass(frozen=True)
class OptimalVelocity:
    type: str  # "cosine" | "triangular" | "tanh"
    params: Mapping[str, float]


@dataclass(frozen=True)
class Leader:
    type: str  # "ring_follow" | "sinusoid"
    v0: float | None = None
    amplitude: float | None = None
    period: float | None = None


@dataclass(frozen=True)
class Perturbation:
    position: tuple[float, float]
    velocity: tuple[float, float]
    seed: int


@dataclass(frozen=True)
class Initial:
    headway: float
    perturbation: Perturbation


@dataclass(frozen=True)
class Simulation:
    dt: float
    duration: float
    time_mode: str  # "lockstep" | "realtime"

    @property
    def steps(self) -> int:
        """Integration steps; a run records steps + 1 states (0..steps)."""
        return int(round(self.duration / self.dt))


@dataclass(frozen=True)
class Link:
    delay: float = 0.0
    jitter: float = 0.0
    loss: float = 0.0

    def to_dict(self) -> dict[str, float]:
        return {"delay": self.delay, "jitter": self.jitter, "loss": self.loss}


@dataclass(frozen=True)
class Network:
    leader: Link
    predecessor: Link
    seed: int


@dataclass(frozen=True)
class Disturbance:
    time: float
    vehicle: int
    set_velocity: float | None = None
    acceleration: float | None = None
    duration: float | None = None

    def to_dict(self) -> dict[str, Any]:
        out: dict[str, Any] = {"time": self.time, "vehicle": self.vehicle}
        for key in ("set_velocity", "acceleration", "duration"):
            if getattr(self, key) is not None:
                out[key] = getattr(self, key)
        return out


@dataclass(frozen=True)
class Fault:
    """One entry of the fault timeline; ``keys`` are the keys its kind has (in order)."""

    kind: str
    time: float
    vehicle: int
    keys: tuple[str, ...]
    duration: float | None = None
    probability: float | None = None
    value: str | None = None
    field: str | None = None
    magnitude: float | None = None
    offset: float | None = None

    def to_dict(self) -> dict[str, Any]:
        return {key: getattr(self, key) for key in self.keys}


@dataclass(frozen=True)
class Safety:
    stale_after: float
    max_speed: float
    future_tolerance: float
    timeout_policy: str  # "hold" | "brake"
    brake_deceleration: float


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    road: Road
    vehicles: Vehicles
    model: Model
    optimal_velocity: OptimalVelocity
    leader: Leader
    initial: Initial
    simulation: Simulation
    network: Network
    safety: Safety
    dynamics: Dynamics = Dynamics()
    world: World = World()
    disturbances: tuple[Disturbance, ...] = ()
    faults: tuple[Fault, ...] = field(default=())

    @property
    def steps(self) -> int:
        return self.simulation.steps

    def to_dict(self) -> dict[str, Any]:
        """The resolved mapping, in the order of the scenario file's sections."""
        leader: dict[str, Any] = {"type": self.leader.type}
        if self.leader.type == "sinusoid":
            leader.update(v0=self.leader.v0, amplitude=self.leader.amplitude, period=self.leader.period)
        p = self.initial.perturbation
        return {
            "name": self.name,
            "description": self.description,
            "road": {
                "type": self.road.type,
                "length": self.road.length,
                "net": self.road.net,
                "route": None if self.road.route is None else list(self.road.route),
                "lanes": None if self.road.lanes is None else list(self.road.lanes),
                "lane": self.road.lane,
            },
            "vehicles": {
                "count": self.vehicles.count,
                "length": self.vehicles.length,
                "overrides": [o.to_dict() for o in self.vehicles.overrides]
                + [w.to_dict() for w in self.vehicles.switches],
                "mix": None,
            },
            "model": {"type": self.model.type, **self.model.params},
            "optimal_velocity": {"type": self.optimal_velocity.type, **self.optimal_velocity.params},
            "leader": leader,
            "initial": {
                "headway": self.initial.headway,
                "perturbation": {"position": list(p.position), "velocity": list(p.velocity), "seed": p.seed},
            },
            "simulation": {
                "dt": self.simulation.dt,
                "duration": self.simulation.duration,
                "time_mode": self.simulation.time_mode,
            },
            "network": {
                "leader": self.network.leader.to_dict(),
                "predecessor": self.network.predecessor.to_dict(),
                "seed": self.network.seed,
            },
            "world": {
                "engine": self.world.engine,
                "seed": self.world.seed,
                "traffic_flow": self.world.traffic_flow,
                "cut_in_policy": self.world.cut_in_policy,
                "gui": self.world.gui,
            },
            "dynamics": {
                "tau": self.dynamics.tau,
                "accel_max": self.dynamics.accel_max,
                "decel_max": self.dynamics.decel_max,
            },
            "disturbances": [d.to_dict() for d in self.disturbances],
            "faults": [f.to_dict() for f in self.faults],
            "safety": {
                "stale_after": self.safety.stale_after,
                "max_speed": self.safety.max_speed,
                "future_tolerance": self.safety.future_tolerance,
                "timeout_policy": self.safety.timeout_policy,
                "brake_deceleration": self.safety.brake_deceleration,
            },
        }

    @classmethod
    def from_dict(cls, s: Mapping[str, Any]) -> Scenario:
        """The typed form of a resolved (already validated) scenario mapping."""
        m, ov, ld, ini, net = s["model"], s["optimal_velocity"], s["leader"], s["initial"], s["network"]
        pert = ini["perturbation"]
        given = s["vehicles"].get("overrides", ())
        dt = s["simulation"]["dt"]
        switched = [o for o in given if from_step(o.get("from_time", 0.0), dt) > 0]
        return cls(
            name=s["name"],
            description=s["description"],
            road=Road(
                s["road"]["type"],
                s["road"]["length"],
                s["road"].get("net"),
                None if s["road"].get("route") is None else tuple(s["road"]["route"]),
                s["road"].get("lane"),
                None if s["road"].get("lanes") is None else tuple(s["road"]["lanes"]),
            ),
            vehicles=Vehicles(
                s["vehicles"]["count"],
                s["vehicles"]["length"],
                tuple(
                    Override(
                        tuple(o["ids"]),
                        _model(o["model"]),
                        Dynamics(**o["dynamics"]),
                    )
                    for o in given
                    if from_step(o.get("from_time", 0.0), dt) == 0
                ),
                tuple(
                    sorted(
                        (
                            Switch(tuple(o["ids"]), _model(o["model"]), o["from_time"], from_step(o["from_time"], dt))
                            for o in switched
                        ),
                        key=lambda w: w.from_step,
                    )
                ),
            ),
            model=Model(m["type"], {k: v for k, v in m.items() if k != "type"}),
            optimal_velocity=OptimalVelocity(ov["type"], {k: v for k, v in ov.items() if k != "type"}),
            leader=Leader(ld["type"], ld.get("v0"), ld.get("amplitude"), ld.get("period")),
            initial=Initial(
                ini["headway"], Perturbation(tuple(pert["position"]), tuple(pert["velocity"]), pert["seed"])
            ),
            simulation=Simulation(**s["simulation"]),
            network=Network(Link(**net["leader"]), Link(**net["predecessor"]), net["seed"]),
            safety=Safety(**s["safety"]),
            dynamics=Dynamics(**s.get("dynamics", {})),
            world=World(**s.get("world", {})),
            disturbances=tuple(Disturbance(**d) for d in s["disturbances"]),
            faults=tuple(Fault(keys=tuple(f), **f) for f in s["faults"]),
        )


def _model(m: Mapping[str, Any]) -> Model:
    return Model(m["type"], {k: v for k, v in m.items() if k != "type"})
