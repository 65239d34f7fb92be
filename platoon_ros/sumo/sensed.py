"""A platoon vehicle's command when SUMO has another vehicle ahead of it (a cut-in).

What a controller reads, by where it comes from:

- **sensed** (the vehicle's own sensor, from SUMO): its predecessor's position (x_i + the
  head-to-head gap to the vehicle actually ahead), velocity and acceleration. While a non-member
  is ahead, ``predecessor.command`` is that vehicle's sensed acceleration (a human broadcasts none);
- **broadcast** (platoon members, through the channel and the fault plan): the leader's and the
  second-ahead's fields, exactly as without SUMO.

Without a cut-in nothing changes: the predecessor's fields are its broadcast, as the internal
world has them. ``world.cut_in_policy``: ``fallback`` (the vehicle runs its law's fallback while
a non-member is ahead: P-OVM, T-OVM become OVM on the sensed predecessor; a law without one keeps
itself), ``keep`` (the law unchanged: a look-to-the-leader law does not see the human at all).
"""

from __future__ import annotations

from collections.abc import Mapping
from types import SimpleNamespace
from typing import Any

import numpy as np

from platoon_ros.model import vehicle
from platoon_ros.model.controllers.base import Neighbour, Observation
from platoon_ros.model.platoon import Platoon
from platoon_ros.sumo.world import Sensed

FIELDS = frozenset({"position", "velocity", "acceleration", "command"})


def law_for(p: Platoon, vehicle_id: int, degraded: bool, policy: str) -> tuple[Any, dict[str, Any]]:
    """The controller vehicle ``vehicle_id`` runs while it senses a non-member ahead."""
    law, k = vehicle.law_of(p, vehicle_id)
    if policy == "fallback" or degraded:
        fb = law.fallback(k)
        if fb is not None:
            return fb
    return law, k


def degraded_of(degraded: Any, k: int) -> bool:
    """Whether 0-based vehicle k runs its fallback: ``degraded`` is the kernel's (N,) or (runs, N)
    bool array, or None (nobody)."""
    if degraded is None:
        return False
    return bool(np.asarray(degraded).reshape(-1)[k])


def sensed_command(
    p: Platoon,
    vehicle_id: int,
    position: float,
    velocity: float,
    delivered: dict[str, np.ndarray],
    sensed: Sensed,
    degraded: bool,
    policy: str,
    acceleration: float = 0.0,
    last_command: float = 0.0,
) -> float:
    """Vehicle ``vehicle_id``'s command on its sensed predecessor; ``delivered``: field -> (N,)
    array of every member's broadcast as vehicle ``vehicle_id`` holds it at this step."""
    held = {
        sender: SimpleNamespace(**{f: float(delivered[f][sender - 1]) for f in delivered if f in FIELDS})
        for sender in range(1, p.count + 1)
    }
    return _evaluate(p, vehicle_id, position, velocity, held, sensed, degraded, policy, acceleration, last_command)[0]


def command_on(
    p: Platoon,
    vehicle_id: int,
    position: float,
    velocity: float,
    held: Mapping[int, Any],
    sensed: Sensed,
    degraded: bool,
    policy: str,
    acceleration: float = 0.0,
    last_command: float = 0.0,
) -> tuple[float, str]:
    """:func:`sensed_command` from the broadcasts a vehicle node holds (sender -> an object with
    the broadcast's fields): what vehicle ``vehicle_id``'s own node runs (the same bits).
    Returns (the command, the name of the law that gave it)."""
    return _evaluate(p, vehicle_id, position, velocity, held, sensed, degraded, policy, acceleration, last_command)


def _evaluate(p, vehicle_id, position, velocity, held, sensed, degraded, policy, acceleration, last_command):
    law, k = law_for(p, vehicle_id, degraded, policy)
    obs = Observation(
        position=position,
        velocity=velocity,
        vehicles_to_leader=p.count - vehicle_id,
        V=p.V.scalar,
        ops=vehicle.FLOAT_OPS,
        dt=p.dt,
        vehicle_length=p.vehicle_length,
        acceleration=acceleration,
        command=last_command,
    )
    own = {"position": sensed.position, "velocity": sensed.velocity, "acceleration": sensed.acceleration}
    own["command"] = sensed.acceleration
    for inp in law.inputs:
        if inp.source == "predecessor":
            obs.predecessor = Neighbour(**{f: own[f] for f in inp.fields})
        else:
            setattr(obs, inp.source, vehicle._neighbour(p, vehicle_id, inp.source, inp.fields, position, held))
    return float(law.acceleration(k, obs)), law.name


class SensedFleet:
    """The engine's Fleet, with the commands of vehicles that sense a non-member ahead replaced."""

    def __init__(self, fleet: Any, world: Any):
        self.fleet, self.world, self.p = fleet, world, fleet.p
        self.fields = fleet.fields | {"position", "velocity", "acceleration", "command"}

    def commands(self, x, v, delivered, degraded, leader_velocity_next, out, own_acc=0.0, own_cmd=0.0) -> None:
        self.fleet.commands(x, v, delivered, degraded, leader_velocity_next, out, own_acc, own_cmd)
        if not self.world.sensed:
            return
        row = {f: a[0] for f, a in delivered.items()}
        for k, seen in self.world.sensed.items():
            out[0, k] = sensed_command(
                self.p,
                k + 1,
                float(x[0, k]),
                float(v[0, k]),
                row,
                seen,
                degraded_of(degraded, k),
                self.world.policy,
                float(np.asarray(own_acc).reshape(-1)[k]) if np.ndim(own_acc) else 0.0,
                float(np.asarray(own_cmd).reshape(-1)[k]) if np.ndim(own_cmd) else 0.0,
            )
