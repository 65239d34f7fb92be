"""The step kernel: the one place that owns the order of a step.

Step j of a batch of runs that share their shapes (``model.batch``):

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
order of a step itself. Each fact the runs share keeps a single run's form; a fact that differs
between runs carries a run axis (``model.batch``), so each run has the bits it has alone.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from platoon_ros.model import batch as batching
from platoon_ros.model import world
from platoon_ros.model.degradation import Degradation
from platoon_ros.model.faults import timeout_acceleration
from platoon_ros.model.spec import Scenario


@dataclass(frozen=True)
class Dynamics:
    """Each vehicle's actuator: the command u_j is clipped to [-decel_max, accel_max], then
    lagged: alpha_j = alpha_{j-1} + (u_j - alpha_{j-1}) (1 - exp(-dt / tau)), alpha_{-1} = 0;
    alpha_j = u_j when tau = 0. Arrays of shape (N,), or (runs, N) in a batch whose runs differ."""

    tau: np.ndarray
    accel_max: np.ndarray
    decel_max: np.ndarray

    @classmethod
    def ideal(cls, count: int) -> Dynamics:
        return cls(np.zeros(count), np.full(count, math.inf), np.full(count, math.inf))

    @classmethod
    def from_scenario(cls, s: Scenario | Mapping[str, Any]) -> Dynamics:
        """Every vehicle's actuator from a resolved scenario's ``dynamics`` and overrides."""
        return cls(*batching.dynamics_arrays(batching.typed(s)))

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
    """The state histories of a batch of runs and the order of their steps.

    ``scenario``: one resolved scenario (a :class:`Scenario` or its mapping) run ``runs`` times, or
    a :class:`~platoon_ros.model.batch.Batch`. ``position``, ``velocity``, ``acceleration``
    (applied) and ``command`` have shape (steps + 1, runs, N); ``acceleration[j]`` is applied from
    step j to j + 1. With ideal dynamics and no law reading commands, ``command`` is
    ``acceleration`` itself. ``p``, ``plan``, ``faults``, ``disturbances``: the first run's.
    """

    def __init__(
        self,
        scenario: Scenario | Mapping[str, Any] | batching.Batch,
        runs: int = 1,
        dynamics: Dynamics | None = None,
        keep_commands: bool = False,
        world_engine: Any = None,
    ):
        b = scenario if isinstance(scenario, batching.Batch) else batching.Batch([scenario], np.zeros(runs, int))
        self.batch = b
        p = self.p = b.platoons[0]
        self.runs, self.n, self.steps, self.dt = b.runs, b.n, b.steps, b.dt
        plans = b.facts(batching.channel_key, batching.channel_plan)
        channels = batching.Facts(
            [batching.fault_plan(s, pl) for s, pl in zip(plans.scenarios, plans.values)], plans.which
        )
        self.plan, self.faults = plans.first, channels.first
        self.channel = self.faults.channel  # what receivers hold once they rejected invalid copies
        self.ideal = all(pl.ideal and not f.changes_channel for pl, f in zip(plans.values, channels.values))
        self._setup_channel(channels)
        self._setup_degradation(channels)
        dists = b.facts(lambda s: s.disturbances, batching.disturbance_plan)
        self.disturbances = dists.first  # the world node adds to it while it runs
        self.shared_disturbances = dists.shared
        self._dist_v = self._dist_a = None  # (steps + 1, runs, N) where the runs' timelines differ
        if not dists.shared:
            if any(d.any_velocity for d in dists.values):
                self._dist_v = dists.stack(lambda d: d.velocity, axis=1)
            if any(d.any_acceleration for d in dists.values):
                self._dist_a = dists.stack(lambda d: d.acceleration, axis=1)
            self._dist_leader_free = ~np.isfinite(dists.stack(lambda d: d.acceleration[:, -1], axis=1))
        profiles = b.facts(lambda s: s.leader, lambda s: world.leader_profile(batching.platoon(s)))
        self.leader_profile = profiles.first if profiles.shared else profiles.stack(axis=1)  # (steps + 2, runs)
        shape = (self.steps + 1, self.runs, self.n)
        self.position = np.empty(shape)
        self.velocity = np.empty(shape)
        self.acceleration = np.empty(shape)
        starts = b.facts(batching.start_key, lambda s: batching.initial_state(s, batching.optimal_velocity(s)))
        self.position[0] = starts.first[0] if starts.shared else starts.stack(lambda xv: xv[0])
        self.velocity[0] = starts.first[1] if starts.shared else starts.stack(lambda xv: xv[1])
        if dynamics is None:
            parts = b.facts(batching.dynamics_key, batching.dynamics_arrays)
            dynamics = Dynamics(
                *(parts.first if parts.shared else [parts.stack(operator.itemgetter(i)) for i in range(3)])
            )
        self.dynamics = dynamics
        self.world_engine = world_engine  # None: the internal integrator (InternalWorld, written in place)
        self.command = self.acceleration if self.dynamics.trivial and not keep_commands else np.empty(shape)
        tau = self.dynamics.tau
        with np.errstate(divide="ignore", over="ignore"):
            self._lag = np.where(tau > 0, -np.expm1(-p.dt / np.where(tau > 0, tau, 1.0)), 1.0)
        # the open-road leader follows its prescribed profile, not an actuator
        self._actuated = np.ones(p.count, dtype=bool)
        if not p.ring:
            self._actuated[-1] = False
        self._half_step = np.empty((self.runs, self.n))
        self._leader_columns = (self.position[:, :, -1], self.velocity[:, :, -1])  # (steps + 1, runs) views

    def _setup_channel(self, channels: batching.Facts) -> None:
        """The delivered steps: one (N, steps + 1) plan shared by every run, or, where the runs'
        channels or faults differ, ``_source``: (steps + 1, runs, N), with flat indices into the
        histories; ``_killed_from`` and the timeout policy likewise shared or per run."""
        n, runs = self.n, self.runs
        self._source = None
        if not self.ideal and not channels.shared:
            self._source = channels.stack(lambda f: f.channel.source.T, axis=1)
        self._sender = np.arange(n)
        self._flat = np.arange(runs * n).reshape(runs, n)
        if not self.ideal and self._source is None:  # (steps + 1, N): the step's offset in the flat history
            source = self.channel.source.T
            self._start_of = np.maximum(source, 0) * (runs * n)
            self._before_of = np.maximum(source - 1, 0) * (runs * n)
            self._virtual = (source < 0).any(axis=1).tolist()
        self.kills = any(f.kills for f in channels.values)
        self._timeouts = None
        self._killed_from = self.faults.killed_from
        if channels.shared:
            return
        self._killed_from = channels.stack(lambda f: f.killed_from)
        # the timeout policy per run: (policy, which runs, brake deceleration per run)
        policies = channels.stack(lambda f: f.timeout_policy)
        brake = channels.stack(lambda f: float(f.brake_deceleration))[:, None]
        self._timeouts = [(pol, (policies == pol)[:, None], brake) for pol in sorted(set(policies.tolist()))]

    def _setup_degradation(self, channels: batching.Facts) -> None:
        """``degradation``: the first run's (events, the world node); where the runs' fault plans
        differ and some follower degrades, ``_degraded``: (steps + 1, runs, N), else one (steps + 1, N)
        rule for all. The laws per vehicle are the batch's (one batch key), so one rule per plan."""
        s0 = self.batch.first
        rules = [Degradation(s0, f) for f in channels.values]
        self.degradation = rules[0]
        self._degraded = None
        if channels.shared or all(d.mask is None for d in rules):
            return
        empty = np.zeros((self.steps + 1, self.n), dtype=bool)
        masks = batching.Facts([empty if d.mask is None else d.mask for d in rules], channels.which)
        self._degraded = masks.stack(axis=1)
        self._any_degraded: np.ndarray = np.asarray(self._degraded.any(axis=(1, 2)))

    # --- the step, in order ---------------------------------------------------------------
    def begin(self, j: int) -> None:
        """Step j starts: its ``set_velocity`` disturbances overwrite v_j."""
        if self.shared_disturbances:
            world.override_velocity(self.disturbances, j, self.velocity[j])
        elif self._dist_v is not None:
            override = self._dist_v[j]
            mask = np.isfinite(override)
            if mask.any():
                np.copyto(self.velocity[j], override, where=mask)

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
        if self._source is not None:
            return self._delivered_per_run(j, fields)
        # one plan for every run: flat indices into the histories (``ChannelPlan.delivered_positions``'
        # values; the extrapolation only at slots that deliver a pre-start state)
        s = self.channel.source[:, j]
        at = self._flat + self._start_of[j]
        virtual = self._virtual[j]
        if "position" in fields:
            real = self.position.reshape(-1).take(at)
            out["position"] = (
                np.where(s >= 0, real, self.position[0] + self.velocity[0] * (s * self.dt)) if virtual else real
            )
        if "velocity" in fields:
            real = self.velocity.reshape(-1).take(at)
            out["velocity"] = np.where(s >= 0, real, self.velocity[0]) if virtual else real
        if "acceleration" in fields or "command" in fields:
            before = self._flat + self._before_of[j]
            for name in ("acceleration", "command"):
                if name in fields:
                    real = getattr(self, name).reshape(-1).take(before)
                    out[name] = np.where(s >= 1, real, 0.0)
        return out

    def _delivered_per_run(self, j: int, fields: set[str] | frozenset[str]) -> dict[str, np.ndarray]:
        """``delivered`` where each run has its own channel: (runs, N) steps, gathered flat."""
        source = self._source
        assert source is not None  # (only called where the runs' channels differ)
        s = source[j]
        block = self.runs * self.n
        at = np.maximum(s, 0) * block + self._flat
        before = np.maximum(s - 1, 0) * block + self._flat
        out: dict[str, np.ndarray] = {}
        if "position" in fields:
            real = self.position.reshape(-1).take(at)
            out["position"] = np.where(s >= 0, real, self.position[0] + self.velocity[0] * (s * self.dt))
        if "velocity" in fields:
            out["velocity"] = np.where(s >= 0, self.velocity.reshape(-1).take(at), self.velocity[0])
        if "acceleration" in fields:
            out["acceleration"] = np.where(s >= 1, self.acceleration.reshape(-1).take(before), 0.0)
        if "command" in fields:
            out["command"] = np.where(s >= 1, self.command.reshape(-1).take(before), 0.0)
        return out

    @property
    def overrides_velocity(self) -> bool:
        """Whether some run has a ``set_velocity`` disturbance (now: the world node adds them)."""
        return self.disturbances.any_velocity if self.shared_disturbances else self._dist_v is not None

    def leader_velocity_next(self, j: int) -> Any:
        """The open-road leader's prescribed velocity at step j + 1 (a float, or (runs,) where the
        runs' leaders differ; None on the ring)."""
        return None if self.leader_profile is None else self.leader_profile[j + 1]

    def dead(self, j: int) -> np.ndarray:
        """Which vehicles the fault plan has killed by step j: (N,), or (runs, N) where runs differ."""
        killed: np.ndarray = self._killed_from <= j
        return killed

    def degraded(self, j: int) -> np.ndarray | None:
        """The followers that run their fallback at slot j (a trigger link is stale): (N,) bool
        shared by every run, (runs, N) where the runs' fault plans differ, or None when none does."""
        if self._degraded is None:
            return self.degradation.at(j)
        return self._degraded[j] if self._any_degraded[j] else None

    def finish(self, j: int, dead: np.ndarray | None = None) -> None:
        """Step j ends: dead vehicles get the timeout policy, commands go through the vehicle
        dynamics, acceleration disturbances replace the applied accelerations, and the state
        advances to step j + 1 (not after the last step)."""
        u = self.command[j]
        if dead is not None and dead.any():
            self._timeout(j, u, dead)
        acc = self.acceleration[j]
        if self.command is not self.acceleration:
            self._actuate(j, u, acc)
        if self.shared_disturbances:
            if self.disturbances.any_acceleration:
                world.apply_overrides(self.disturbances, j, acc)
        elif self._dist_a is not None:
            override = self._dist_a[j]
            mask = np.isfinite(override)
            if mask.any():
                np.copyto(acc, override, where=mask)
        if j < self.steps:
            if self.world_engine is None:
                self._advance(j, acc)
            else:
                self.position[j + 1], self.velocity[j + 1] = self.world_engine.advance(self, j, acc)

    def _timeout(self, j: int, u: np.ndarray, dead: np.ndarray) -> None:
        f, v = self.faults, self.velocity[j]
        if dead.ndim == 1 and self._timeouts is None:
            previous = self.acceleration[j - 1][..., dead] if j else None
            u[..., dead] = timeout_acceleration(f.timeout_policy, previous, v[..., dead], f.brake_deceleration, self.dt)
            return
        dead = np.broadcast_to(dead, u.shape)
        timeouts = self._timeouts or [(f.timeout_policy, True, f.brake_deceleration)]
        for policy, rows, brake in timeouts:
            m = dead & rows
            if m.any():
                previous = self.acceleration[j - 1][m] if j else None
                brake_m: Any = np.broadcast_to(brake, u.shape)[m] if np.ndim(brake) else brake
                u[m] = timeout_acceleration(policy, previous, v[m], brake_m, self.dt)

    def _advance(self, j: int, acc: np.ndarray) -> None:
        """``world.advance`` written into the histories: the same operations in the same order
        (v' = v + a dt; x' = x + 0.5 (v + v') dt; the open-road leader exactly on its profile)."""
        dt, x, v = self.dt, self.position[j], self.velocity[j]
        x_next, v_next, half = self.position[j + 1], self.velocity[j + 1], self._half_step
        np.multiply(acc, dt, out=v_next)
        np.add(v, v_next, out=v_next)
        np.add(v, v_next, out=half)
        np.multiply(0.5, half, out=half)
        np.multiply(half, dt, out=half)
        np.add(x, half, out=x_next)
        profile = self.leader_profile
        if profile is None:
            return
        target = profile[j + 1]
        x_leader, v_leader = self._leader_columns
        if self.shared_disturbances:
            if math.isfinite(self.disturbances.acceleration[j, -1]):
                return
            # the prescribed velocity exactly, not v + ((v' - v) / dt) dt with its round-off
            v_leader[j + 1] = target
            x_leader[j + 1] = x_leader[j] + 0.5 * (v_leader[j] + target) * dt
            return
        free = self._dist_leader_free[j]
        rows: Any = slice(None) if free.all() else (free if free.any() else None)
        if rows is None:
            return
        if isinstance(rows, np.ndarray) and np.ndim(target):
            target = target[rows]
        v_next[rows, -1] = target
        x_next[rows, -1] = x[rows, -1] + 0.5 * (v[rows, -1] + target) * dt

    def _actuate(self, j: int, u: np.ndarray, out: np.ndarray) -> None:
        d = self.dynamics
        clipped = np.clip(u, -d.decel_max, d.accel_max)
        previous = self.acceleration[j - 1] if j else 0.0
        lagged = previous + (clipped - previous) * self._lag
        out[...] = np.where(d.tau > 0, lagged, clipped)
        out[..., ~self._actuated] = u[..., ~self._actuated]


def run_batch(kernel: StepKernel, source: Any) -> None:
    """Drive ``kernel`` through every step with a vectorised acceleration ``source``
    (``source.commands(x, v, delivered, degraded, leader_velocity_next, out, own_acc, own_cmd)``).

    The same calls as a step-by-step driver makes, with what cannot change during a run of the
    engine (nobody adds disturbances) looked up once: a step costs microseconds here."""
    fields = source.fields
    position, velocity, acceleration, command = kernel.position, kernel.velocity, kernel.acceleration, kernel.command
    begin = kernel.begin if kernel.overrides_velocity else None
    degraded = kernel.degraded
    dead = kernel.dead if kernel.kills else None
    profile = kernel.leader_profile
    delivered, commands, finish = kernel.delivered, source.commands, kernel.finish
    for j in range(kernel.steps + 1):
        if begin is not None:
            begin(j)
        commands(
            position[j],
            velocity[j],
            delivered(j, fields),
            degraded(j),
            None if profile is None else profile[j + 1],
            command[j],
            acceleration[j - 1] if j else 0.0,
            command[j - 1] if j else 0.0,
        )
        finish(j, None if dead is None else dead(j))
    release = getattr(source, "release", None)
    if release is not None:
        release()
