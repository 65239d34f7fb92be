"""The paper's integrator: forward Euler for velocity, Heun for position (Section 4)."""

from __future__ import annotations

from typing import Any

import numpy as np

# floats (a vehicle node) or numpy arrays (the engine): the same arithmetic on both


def step(position: Any, velocity: Any, acceleration: Any, dt: float) -> tuple[Any, Any]:
    """One step: v' = v + a dt; x' = x + (v + v') dt / 2. Returns (x', v')."""
    new_velocity = velocity + acceleration * dt
    new_position = position + 0.5 * (velocity + new_velocity) * dt
    return new_position, new_velocity


def sinusoid_leader_velocity(step_index: Any, dt: float, v0: float, amplitude: float, period: float) -> Any:
    """The open-road leader's velocity at step j: exactly v0 + A sin(2 pi j dt / p)."""
    return v0 + amplitude * np.sin(2.0 * np.pi * np.asarray(step_index) * dt / period)


def linear_step(P: np.ndarray, A: np.ndarray, m: int, dt: float) -> None:
    """``step`` linearised, into the first 2m rows of a one-step map P over a state (x, v, ...):
    x' = x + v dt + (A S) dt^2 / 2, v' = v + (A S) dt, A the accelerations' rows (m, size) over S."""
    P[:m, :m] = np.eye(m)
    P[:m, m : 2 * m] = dt * np.eye(m)
    P[:m] += 0.5 * dt * dt * A
    P[m : 2 * m, m : 2 * m] = np.eye(m)
    P[m : 2 * m] += dt * A
