"""The in-process reference engine: a whole scenario integrated with numpy, no ROS graph.

It is the oracle the distributed runtime is tested against, and the engine for sweeps:
``simulate(s, a=..., b=...)`` runs many sensitivities at once, vectorised across runs
and vehicles. It models the same channel (``model.channel``) and the same disturbances
as the world node, so a lockstep ROS run equals it step for step.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from platoon_ros.model import control, world
from platoon_ros.model.platoon import Platoon, channel_plan, disturbance_plan, headways, initial_state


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
    runs, n, steps, dt = a_arr.size, p.count, p.steps, p.dt
    a_col, b_col = a_arr[:, None].copy(), b_arr[:, None].copy()
    a_run, b_run = a_arr.copy(), b_arr.copy()

    pos = np.empty((steps + 1, runs, n))
    vel = np.empty((steps + 1, runs, n))
    acc = np.empty((steps + 1, runs, n))
    x0, v0 = initial_state(s)
    pos[0], vel[0] = x0, v0

    plan = channel_plan(s)
    ideal = plan.ideal
    dist = disturbance_plan(s)
    profile = world.leader_profile(p)
    to_leader = (n - np.arange(1, n)).astype(float)  # N - i for followers 1..N-1
    L = p.ring_length
    model = p.model

    for j in range(steps + 1):
        world.override_velocity(dist, j, vel[j])
        x, v = pos[j], vel[j]
        seen = x if ideal else plan.delivered_positions(j, pos, vel)
        fx, fv = x[:, :-1], v[:, :-1]
        pred = seen[:, 1:]
        lead = seen[:, -1:]
        second = None
        if model == "fovm":
            second = np.empty_like(fx)
            second[:, :-1] = seen[:, 2:]
            second[:, -1] = seen[:, 0] + L if p.ring else 2.0 * pred[:, -1] - fx[:, -1]
        acc[j][:, :-1] = control.follower_acceleration(model, p.V, a_col, b_col, fx, fv, pred, lead, second,
                                                       to_leader)
        if p.ring:
            ahead = seen[:, 0] + L
            second_l = seen[:, 1] + L if model == "fovm" else None
            acc[j][:, -1] = control.ring_leader_acceleration(model, p.V, a_run, b_run, x[:, -1], v[:, -1],
                                                             ahead, second_l)
        else:
            acc[j][:, -1] = (profile[j + 1] - v[:, -1]) / dt
        world.apply_overrides(dist, j, acc[j])
        if j < steps:
            pos[j + 1], vel[j + 1] = world.advance(p, dist, j, x, v, acc[j], profile)

    time = np.arange(steps + 1) * dt
    return RunResult(s, time, pos, vel, acc, find_collisions(pos, p))


def find_collisions(position: np.ndarray, p: Platoon) -> list[tuple[int, int, int, float]]:
    """(run, step, vehicle, headway) wherever a headway first drops below the vehicle length.

    One entry per episode: a vehicle that stays too close is reported once until it recovers.
    """
    h = headways(position, p.ring_length)
    below = h < p.vehicle_length  # NaN (open-road leader) compares False
    starts = below.copy()
    starts[1:] &= ~below[:-1]
    out = []
    for step, run, k in zip(*np.nonzero(starts)):
        out.append((int(run), int(step), int(k) + 1, float(h[step, run, k])))
    out.sort(key=lambda c: (c[0], c[1], c[2]))
    return out
