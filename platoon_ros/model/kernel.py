"""The step kernel: the one place that owns the order of a step.

Step j of a run, for a batch of runs that share their shapes:

1. :meth:`StepKernel.begin`: the ``set_velocity`` disturbances of step j overwrite v_j;
2. :meth:`StepKernel.delivered`: what the channel (after the fault plan and the receivers'
   checks) delivers from every sender at slot j: position, velocity, acceleration;
3. an acceleration source writes the commands of step j into ``command[j]``: the
   in-process engine's :class:`~platoon_ros.model.fleet.Fleet` computes them, the world
   node collects them from the vehicle nodes;
4. :meth:`StepKernel.finish`: the timeout policy answers for dead vehicles, the vehicle
   dynamics turn commands into applied accelerations (:class:`Dynamics`), acceleration
   disturbances replace those, and the integrator advances to step j + 1.

The in-process engine and the world node are two drivers of this kernel; neither writes the
order of a step itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.model import world
from platoon_ros.model.degradation import Degradation
from platoon_ros.model.faults import FaultPlan, timeout_acceleration
from platoon_ros.model.platoon import Platoon, channel_plan, disturbance_plan, initial_state
from platoon_ros.model.spec import Scenario


@dataclass(frozen=True)
class Dynamics:
    """Each vehicle's actuator: the command u_j is clipped to [-decel_max, accel_max], then
    lagged: alpha_j = alpha_{j-1} + (u_j - alpha_{j-1}) (1 - exp(-dt / tau)), alpha_{-1} = 0;
    alpha_j = u_j when tau = 0. Arrays of shape (N,)."""

    tau: np.ndarray
    accel_max: np.ndarray
    decel_max: np.ndarray

    @classmethod
    def ideal(cls, count: int) -> Dynamics:
        return cls(np.zeros(count), np.full(count, math.inf), np.full(count, math.inf))

    @classmethod
    def from_scenario(cls, s: Scenario) -> Dynamics:
        """Every vehicle's actuator from a resolved scenario's ``dynamics`` and its overrides'."""
        n, d = s.vehicles.count, s.dynamics
        out = cls(np.full(n, float(d.tau)), np.full(n, float(d.accel_max)), np.full(n, float(d.decel_max)))
        for o in s.vehicles.overrides:  # vehicles with dynamics of their own
            idx = np.asarray(o.ids) - 1
            out.tau[idx], out.accel_max[idx], out.decel_max[idx] = (
                o.dynamics.tau,
                o.dynamics.accel_max,
                o.dynamics.decel_max,
            )
        return out

    @property
    def trivial(self) -> bool:
        """Point masses: the applied acceleration is the command, bit for bit."""
        return bool(np.all(self.tau == 0) and np.all(np.isinf(self.accel_max)) and np.all(np.isinf(self.decel_max)))


class InternalWorld:
    """The world engine that advances the state: today's integrator (``model.world.advance``).
    Another engine (``platoon_ros.sumo.world.SumoWorld``) has the same ``advance``."""

    def advance(self, kernel: StepKernel, j: int, acc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(x_{j+1}, v_{j+1}) from the state at step j and the applied accelerations ``acc``."""
        return world.advance(
            kernel.p, kernel.disturbances, j, kernel.position[j], kernel.velocity[j], acc, kernel.leader_profile
        )


class StepKernel:
    """The state histories of ``runs`` runs of one scenario and the order of their steps.

    ``position``, ``velocity``, ``acceleration`` (applied) and ``command`` have shape
    (steps + 1, runs, N); ``acceleration[j]`` is applied from step j to j + 1. With ideal
    dynamics and no law reading commands, ``command`` is ``acceleration`` itself.
    """

    def __init__(
        self,
        scenario: Scenario,
        runs: int = 1,
        dynamics: Dynamics | None = None,
        keep_commands: bool = False,
        world_engine: Any = None,
    ):
        p = self.p = Platoon.from_scenario(scenario)
        self.runs, self.n, self.steps = runs, p.count, p.steps
        self.plan = channel_plan(scenario)
        self.faults = FaultPlan.from_scenario(scenario, self.plan)
        self.channel = self.faults.channel  # what receivers hold once they rejected invalid copies
        self.ideal = self.plan.ideal and not self.faults.changes_channel
        self.disturbances = disturbance_plan(scenario)
        self.degradation = Degradation(scenario, self.faults)
        self.leader_profile = world.leader_profile(p)
        shape = (p.steps + 1, runs, p.count)
        self.position = np.empty(shape)
        self.velocity = np.empty(shape)
        self.acceleration = np.empty(shape)
        self.position[0], self.velocity[0] = initial_state(scenario)
        self._sender = np.arange(p.count)
        self.dynamics = dynamics or Dynamics.from_scenario(scenario)
        self.world_engine = world_engine if world_engine is not None else InternalWorld()  # advances the state
        self.command = self.acceleration if self.dynamics.trivial and not keep_commands else np.empty(shape)
        tau = self.dynamics.tau
        with np.errstate(divide="ignore", over="ignore"):
            self._lag = np.where(tau > 0, -np.expm1(-p.dt / np.where(tau > 0, tau, 1.0)), 1.0)
        # the open-road leader follows its prescribed profile, not an actuator
        self._actuated = np.ones(p.count, dtype=bool)
        if not p.ring:
            self._actuated[-1] = False

    # --- the step, in order ---------------------------------------------------------------
    def begin(self, j: int) -> None:
        """Step j starts: its ``set_velocity`` disturbances overwrite v_j."""
        world.override_velocity(self.disturbances, j, self.velocity[j])

    def delivered(self, j: int, fields: set[str] | frozenset[str] = frozenset({"position"})) -> dict[str, np.ndarray]:
        """Each sender's broadcast as receivers hold it at slot j: field -> (runs, N) array.

        A message describing step s carries x_s, v_s and the acceleration applied from s - 1
        to s; before any real message, the step-0 state extrapolated back at constant velocity
        (``model.channel``) with zero acceleration.
        """
        out: dict[str, np.ndarray] = {}
        if self.ideal:
            if "position" in fields:
                out["position"] = self.position[j]
            if "velocity" in fields:
                out["velocity"] = self.velocity[j]
            if "acceleration" in fields:
                out["acceleration"] = self.acceleration[j - 1] if j else np.zeros((self.runs, self.n))
            if "command" in fields:
                out["command"] = self.command[j - 1] if j else np.zeros((self.runs, self.n))
            return out
        s = self.channel.source[:, j]
        idx = self._sender
        if "position" in fields:
            out["position"] = self.channel.delivered_positions(j, self.position, self.velocity)
        if "velocity" in fields:
            real = self.velocity[np.maximum(s, 0), :, idx].T
            out["velocity"] = np.where(s >= 0, real, self.velocity[0][:, idx])
        if "acceleration" in fields:
            real = self.acceleration[np.maximum(s - 1, 0), :, idx].T
            out["acceleration"] = np.where(s >= 1, real, 0.0)
        if "command" in fields:
            real = self.command[np.maximum(s - 1, 0), :, idx].T
            out["command"] = np.where(s >= 1, real, 0.0)
        return out

    def leader_velocity_next(self, j: int) -> np.ndarray | None:
        """The open-road leader's prescribed velocity at step j + 1 (None on the ring)."""
        return None if self.leader_profile is None else self.leader_profile[j + 1]

    def dead(self, j: int) -> np.ndarray:
        """(N,) which vehicles the fault plan has killed by step j."""
        return self.faults.killed_from <= j

    def finish(self, j: int, dead: np.ndarray | None = None) -> None:
        """Step j ends: dead vehicles get the timeout policy, commands go through the vehicle
        dynamics, acceleration disturbances replace the applied accelerations, and the state
        advances to step j + 1 (not after the last step)."""
        u = self.command[j]
        if dead is not None and dead.any():
            previous = self.acceleration[j - 1][..., dead] if j else None
            u[..., dead] = timeout_acceleration(
                self.faults.timeout_policy,
                previous,
                self.velocity[j][..., dead],
                self.faults.brake_deceleration,
                self.p.dt,
            )
        acc = self.acceleration[j]
        if self.command is not self.acceleration:
            self._actuate(j, u, acc)
        world.apply_overrides(self.disturbances, j, acc)
        if j < self.steps:
            self.position[j + 1], self.velocity[j + 1] = self.world_engine.advance(self, j, acc)

    def _actuate(self, j: int, u: np.ndarray, out: np.ndarray) -> None:
        d = self.dynamics
        clipped = np.clip(u, -d.decel_max, d.accel_max)
        previous = self.acceleration[j - 1] if j else 0.0
        lagged = previous + (clipped - previous) * self._lag
        out[...] = np.where(d.tau > 0, lagged, clipped)
        out[..., ~self._actuated] = u[..., ~self._actuated]

    def degraded(self, j: int) -> np.ndarray | None:
        """(N,) bool: the followers that run their fallback at slot j (a trigger link is stale), or None."""
        return self.degradation.at(j)


def run_batch(kernel: StepKernel, source: Any) -> None:
    """Drive ``kernel`` through every step with a vectorised acceleration ``source``
    (``source.commands(x, v, delivered, degraded, leader_velocity_next, out)``)."""
    fields = source.fields
    kills = bool(kernel.faults.kills)
    for j in range(kernel.steps + 1):
        kernel.begin(j)
        x, v = kernel.position[j], kernel.velocity[j]
        own_acc = kernel.acceleration[j - 1] if j else 0.0
        own_cmd = kernel.command[j - 1] if j else 0.0
        source.commands(
            x,
            v,
            kernel.delivered(j, fields),
            kernel.degraded(j),
            kernel.leader_velocity_next(j),
            kernel.command[j],
            own_acc,
            own_cmd,
        )
        kernel.finish(j, kernel.dead(j) if kills else None)
